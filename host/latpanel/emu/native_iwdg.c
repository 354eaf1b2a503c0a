/* IWDG, the independent watchdog, at 0x40003000 (RM0090 Rev 21 section 19; registers 19.4).
 *
 * KR: 0xCCCC starts the watchdog, the counter counting down from 0xFFF; 0xAAAA reloads it with RLR;
 * 0x5555 unlocks PR and RLR, any other key locks them again (19.3.2). Once started it cannot be
 * stopped; only a reset does. The counter runs at f_LSI / 4 x 2^PR with f_LSI = 32 kHz (DS8626 Rev 12
 * table 35, typical), and the reset comes (RLR + 1) counter periods after the reload: the timeout
 * table of 19.3.3 (PR = 0: 0.125 ms for RL = 0, 512 ms for RL = 0xFFF). Then the RCC's IWDGRSTF is
 * set and the machine resets the system (the watchdog_reset callback).
 *
 * A PR or RLR write takes effect after the update into the LSI domain, while SR.PVU / SR.RVU is set,
 * "up to five LSI cycles" (19.4.4; taken as exactly five); a write during its update is ignored
 * ("can be updated only when PVU bit is reset"). The LSI is treated as running from the write on.
 * Not modelled: the hardware watchdog option (WDG_SW = 0 starts it at reset), LSI forced on in
 * RCC_CSR. The firmware kicks it on every pass of its main loop: in Python each kick cost a call
 * into the machine, about a tenth of the emulator's time while streaming. */
#include <stddef.h>

#include "native.h"

#define LSI_HZ 32000u
#define UPDATE_PS (5u * PS_PER_S / LSI_HZ)
#define KEY_START 0xCCCCu
#define KEY_RELOAD 0xAAAAu
#define KEY_UNLOCK 0x5555u
#define SR_PVU 1u
#define SR_RVU 2u
enum { PR, RLR };

typedef unsigned __int128 u128;

/* One counter period, in ps times LSI_HZ (kept exact). */
static uint64_t period(const lp_iwdg *w) { return (4ull << (w->pr < 6u ? w->pr : 6u)) * PS_PER_S; }

static uint32_t counter_at(const lp_iwdg *w, uint64_t t)
{
    return (uint32_t)(w->c0 - (uint64_t)((u128)(t - w->t0) * LSI_HZ / period(w)));
}

/* When the watchdog resets the chip, at the current prescaler. */
static uint64_t timeout(const lp_iwdg *w)
{
    if (!w->running) {
        return LP_NEVER;
    }
    return w->t0 + (uint64_t)(((u128)(w->c0 + 1u) * period(w) + LSI_HZ - 1u) / LSI_HZ);
}

void lp_iwdg_reset(lp_native *n)
{
    lp_iwdg *w = &n->iwdg;
    w->pr = 0;
    w->rlr = 0xFFF;
    w->pending[PR] = w->pending[RLR] = 0;
    w->unlocked = w->running = 0;
    w->t0 = 0;
    w->c0 = 0xFFF;
}

uint64_t lp_iwdg_next_event(lp_native *n)
{
    const lp_iwdg *w = &n->iwdg;
    uint64_t t = timeout(w);
    for (int k = PR; k <= RLR; k++) {
        if (w->pending[k] && w->pending_at[k] < t) {
            t = w->pending_at[k];
        }
    }
    return t;
}

void lp_iwdg_advance(lp_native *n, uint64_t now)
{
    lp_iwdg *w = &n->iwdg;
    for (;;) {
        int first = -1;
        for (int k = PR; k <= RLR; k++) { /* the earlier update first; PR before RLR at the same time */
            if (w->pending[k] && w->pending_at[k] <= now && (first < 0 || w->pending_at[k] < w->pending_at[first])) {
                first = k;
            }
        }
        uint64_t t_out = timeout(w);
        if (first >= 0 && w->pending_at[first] <= t_out) {
            uint64_t t = w->pending_at[first];
            if (w->running) { /* the counter goes on from its value then, at the new rate */
                w->c0 = counter_at(w, t);
                w->t0 = t;
            }
            *(first == PR ? &w->pr : &w->rlr) = w->pending_value[first];
            w->pending[first] = 0;
        } else if (t_out <= now) {
            w->running = 0;
            if (n->s.watchdog_reset != NULL) {
                n->s.watchdog_reset();
            }
            return;
        } else {
            return;
        }
    }
}

uint32_t lp_iwdg_read(lp_native *n, uint32_t offset, uint32_t size)
{
    const lp_iwdg *w = &n->iwdg;
    uint32_t reg = offset & ~3u, word = 0;
    if (reg == 0x0C) {
        word = (w->pending[PR] ? SR_PVU : 0u) | (w->pending[RLR] ? SR_RVU : 0u);
    } else if (reg == 0x04 || reg == 0x08) { /* what was written, also while it is on its way */
        int k = reg == 0x04 ? PR : RLR;
        word = w->pending[k] ? w->pending_value[k] : (k == PR ? w->pr : w->rlr);
    } /* KR is write-only */
    return lp_lane(word, offset, size);
}

void lp_iwdg_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_iwdg *w = &n->iwdg;
    uint64_t now = lp_now(n);
    uint32_t reg = offset & ~3u, word = lp_merge_write(0, offset, size, value);
    if (reg == 0x00) {
        uint32_t key = word & 0xFFFFu;
        w->unlocked = key == KEY_UNLOCK;
        if (key == KEY_START && !w->running) {
            w->running = 1;
            w->t0 = now;
            w->c0 = 0xFFF;
        } else if (key == KEY_RELOAD && w->running) {
            w->t0 = now;
            w->c0 = w->rlr;
        }
    } else if ((reg == 0x04 || reg == 0x08) && w->unlocked) {
        int k = reg == 0x04 ? PR : RLR;
        if (!w->pending[k]) {
            w->pending[k] = 1;
            w->pending_at[k] = now + UPDATE_PS;
            w->pending_value[k] = word & (k == PR ? 7u : 0xFFFu);
        }
    }
}
