/* TIM2 (0x40000000, IRQ 28, 32-bit counter) and TIM3 (0x40000400, IRQ 29, 16-bit), the
 * general-purpose timers of RM0090 Rev 21 section 18 (registers 18.4), in edge-aligned upcounting.
 *
 * The counter clock CK_CNT is the APB1 timer clock (PCLK1, x2 when the APB1 prescaler is not 1,
 * 7.2) divided by PSC + 1; CK_PSC edges lie on a fixed grid from the moment the model first saw
 * that clock, so CNT is computed exactly from emulated time. The counter counts 0..ARR and
 * overflows to 0 with an update event (18.3.2): UIF (unless UDIS), the preload registers are loaded
 * (PSC always, ARR when ARPE, CCRx when OCxPE), and in one-pulse mode CEN clears ("counter stops
 * counting at the next update event", 18.4.1). EGR.UG re-initialises the counter and the prescaler
 * counter and loads the preloads; with URS = 1 it sets no UIF (18.4.1). UIF.UIE (and CCxIF.CCxIE,
 * TIF.TIE) drive the interrupt line (18.4.4). SR bits clear by writing 0.
 *
 * Output compare (18.3.9-18.3.10, 18.4.7): OCxREF in PWM mode 1 is active while CNT < CCRx, in PWM
 * mode 2 while CNT >= CCRx (always compared, also while the counter is stopped); 100/101 force it,
 * 001/010/011 set/clear/toggle it on a match, 000 freezes it. The channel output is OCxREF xor CCxP
 * when CCxE, else not driven. A channel wired to a pin (TIM3_CH3 on PB0 in AF2) is connected to
 * that GPIO port (lp_gpio_connect_timer), which traces the pin while it is in that alternate
 * function; every change is reported at its exact time.
 *
 * Not modelled: down/center-aligned counting, input capture, slave modes and triggers (SMCR),
 * DMA bursts (DCR/DMAR stored), the clock-division CKD, OCxFE/OCxCE. */
#include "native.h"

#define CR1_CEN 1u
#define CR1_UDIS 2u
#define CR1_URS 4u
#define CR1_OPM 8u
#define CR1_ARPE 0x80u
#define SR_UIF 1u
#define SR_TIF 0x40u
#define EGR_UG 1u
#define EGR_TG 0x40u
#define SR_RC_W0 0x1E5Fu
#define IRQ_SOURCES 0x5Fu

typedef unsigned __int128 u128;

static lp_tim *tim(lp_native *n, int which) { return &n->tim[which]; }

/* ---- the clock grid */

static uint64_t tick_at(const lp_tim *t, uint64_t ps) { return (uint64_t)((u128)(ps - t->epoch) * t->hz / PS_PER_S); }

static uint64_t time_of(const lp_tim *t, uint64_t k)
{
    if (t->hz == 0) { /* no clock: nothing happens */
        return LP_NEVER;
    }
    return t->epoch + (uint64_t)(((u128)k * PS_PER_S + t->hz - 1u) / t->hz);
}

static void clock(lp_native *n, lp_tim *t, uint64_t now)
{
    uint64_t hz = n->s.apb1_timer_hz;
    if (hz != t->hz) { /* first use, or the clock tree changed: a new grid from now */
        t->hz = hz;
        t->epoch = now;
        t->tick = 0;
    }
}

/* ---- counting */

static int is_output(const lp_tim *t, int i) { return ((t->ccmr[i >> 1] >> (8 * (i & 1))) & 3u) == 0; }
static unsigned ocm(const lp_tim *t, int i) { return (t->ccmr[i >> 1] >> (8 * (i & 1) + 4)) & 7u; }
static int preloaded(const lp_tim *t, int i) { return (t->ccmr[i >> 1] >> (8 * (i & 1) + 3)) & 1u; }

/* CK_CNT increments to the next overflow (CNT past ARR). */
static uint64_t to_overflow(const lp_tim *t)
{
    return (uint64_t)((t->arr_active - t->cnt) & t->mask) + 1u;
}

/* CK_CNT increments to the next overflow or compare match; *overflow says which. */
static uint64_t next(const lp_tim *t, int *overflow)
{
    uint64_t j_overflow = to_overflow(t), j = j_overflow;
    for (int i = 0; i < 4; i++) {
        if (is_output(t, i)) {
            uint64_t jm = (uint64_t)((t->ccr_active[i] - t->cnt) & t->mask);
            if (jm > 0 && jm < j) {
                j = jm;
            }
        }
    }
    *overflow = j == j_overflow;
    return j;
}

static uint64_t event_tick(const lp_tim *t, uint64_t j) { return t->tick + ((uint64_t)t->psc_active + 1u) * j - t->phase; }

static void update_event(lp_tim *t, int by_counter)
{
    if (t->cr1 & CR1_UDIS) {
        return;
    }
    t->psc_active = t->psc;
    t->arr_active = t->arr;
    for (int i = 0; i < 4; i++) {
        if (preloaded(t, i)) {
            t->ccr_active[i] = t->ccr[i];
        }
    }
    if (by_counter || !(t->cr1 & CR1_URS)) {
        t->sr |= SR_UIF;
    }
    if (t->cr1 & CR1_OPM) {
        t->cr1 &= ~CR1_CEN;
    }
}

static void compare(lp_tim *t)
{
    for (int i = 0; i < 4; i++) {
        if (is_output(t, i) && t->cnt == t->ccr_active[i]) {
            t->sr |= 2u << i; /* CCxIF */
            unsigned m = ocm(t, i);
            if (m == 1u || m == 2u) {
                t->ref[i] = m == 1u;
            } else if (m == 3u) {
                t->ref[i] ^= 1u;
            }
        }
    }
}

static int oc_ref(const lp_tim *t, int i)
{
    switch (ocm(t, i)) {
    case 6: return t->cnt < t->ccr_active[i];
    case 7: return t->cnt >= t->ccr_active[i];
    case 4: return 0;
    case 5: return 1;
    default: return t->ref[i];
    }
}

int lp_tim_channel_level(lp_native *n, int which, int channel)
{
    const lp_tim *t = tim(n, which);
    int i = channel - 1;
    if (!((t->ccer >> (4 * i)) & 1u) || !is_output(t, i)) {
        return -1;
    }
    return oc_ref(t, i) ^ (int)((t->ccer >> (4 * i + 1)) & 1u);
}

static void changed(lp_native *n, int which, uint64_t at)
{
    lp_tim *t = tim(n, which);
    lp_irq(n, t->irq_number, (t->sr & t->dier & IRQ_SOURCES) != 0);
    for (int i = 0; i < 4; i++) {
        if (t->out_port[i] >= 0) {
            lp_gpio_refresh(n, t->out_port[i], t->out_pin[i], at);
        }
    }
}

void lp_tim_advance(lp_native *n, int which, uint64_t now)
{
    lp_tim *t = tim(n, which);
    if (t->hz == 0) {
        clock(n, t, now);
    }
    while (t->cr1 & CR1_CEN) {
        int overflow;
        uint64_t j = next(t, &overflow);
        uint64_t k = event_tick(t, j);
        uint64_t at = time_of(t, k);
        if (at > now) {
            break;
        }
        t->tick = k;
        t->phase = 0;
        if (overflow) {
            t->cnt = 0;
            update_event(t, 1);
        } else {
            t->cnt = (uint32_t)((t->cnt + j) & t->mask);
        }
        compare(t);
        changed(n, which, at);
    }
    if (t->cr1 & CR1_CEN) {
        uint64_t k = tick_at(t, now);
        uint64_t counted = t->phase + k - t->tick, div = (uint64_t)t->psc_active + 1u;
        t->cnt = (uint32_t)((t->cnt + counted / div) & t->mask);
        t->phase = counted % div;
        t->tick = k;
    }
    clock(n, t, now);
}

/* The next overflow or compare match: a flag, a preload, the output on its pin. */
uint64_t lp_tim_next_change(lp_native *n, int which)
{
    const lp_tim *t = tim(n, which);
    if (!(t->cr1 & CR1_CEN)) {
        return LP_NEVER;
    }
    int overflow;
    return time_of(t, event_tick(t, next(t, &overflow)));
}

/* A change that may raise the interrupt line: the next update when UIE (or any change when a
 * compare interrupt is enabled); a compare that only moves a pin is not one. */
uint64_t lp_tim_next_event(lp_native *n, int which)
{
    const lp_tim *t = tim(n, which);
    if (!(t->cr1 & CR1_CEN) || !(t->dier & IRQ_SOURCES)) {
        return LP_NEVER;
    }
    if (t->dier & 0x5Eu || t->cr1 & CR1_UDIS) { /* CCxIE, TIE; UDIS: judged change by change */
        return lp_tim_next_change(n, which);
    }
    return time_of(t, event_tick(t, to_overflow(t)));
}

void lp_tim_connect_output(lp_native *n, int which, int channel, int port, int pin)
{
    tim(n, which)->out_port[channel - 1] = (int8_t)port;
    tim(n, which)->out_pin[channel - 1] = (int8_t)pin;
}

void lp_tim_init(lp_native *n, int which)
{
    lp_tim *t = tim(n, which);
    t->mask = which == 0 ? 0xFFFFFFFFu : 0xFFFFu;
    t->irq_number = which == 0 ? 28 : 29;
    for (int i = 0; i < 4; i++) {
        t->out_port[i] = t->out_pin[i] = -1;
    }
}

void lp_tim_reset(lp_native *n, int which)
{
    lp_tim *t = tim(n, which);
    t->cr1 = t->cr2 = t->smcr = t->dier = t->sr = 0;
    t->ccmr[0] = t->ccmr[1] = t->ccer = 0;
    t->psc = t->psc_active = 0;
    t->arr = t->arr_active = t->mask; /* 18.4.12: reset 0xFFFF FFFF (16 bits on TIM3) */
    for (int i = 0; i < 4; i++) {
        t->ccr[i] = t->ccr_active[i] = 0;
        t->ref[i] = 0;
    }
    t->dcr = t->dmar = t->or_ = 0;
    t->cnt = 0;
    t->phase = t->tick = 0;
    t->hz = 0;
    t->epoch = 0;
    changed(n, which, lp_now(n));
}

/* ---- registers */

static uint32_t word(const lp_tim *t, uint32_t reg)
{
    switch (reg) {
    case 0x00: return t->cr1;
    case 0x04: return t->cr2;
    case 0x08: return t->smcr;
    case 0x0C: return t->dier;
    case 0x10: return t->sr;
    case 0x18: return t->ccmr[0];
    case 0x1C: return t->ccmr[1];
    case 0x20: return t->ccer;
    case 0x24: return t->cnt;
    case 0x28: return t->psc;
    case 0x2C: return t->arr;
    case 0x34: case 0x38: case 0x3C: case 0x40: return t->ccr[(reg - 0x34u) / 4u];
    case 0x48: return t->dcr;
    case 0x4C: return t->dmar;
    case 0x50: return t->or_;
    default: return 0;
    }
}

uint32_t lp_tim_read(lp_native *n, int which, uint32_t offset, uint32_t size)
{
    lp_tim_advance(n, which, lp_now(n));
    return lp_lane(word(tim(n, which), offset & ~3u), offset, size);
}

void lp_tim_write(lp_native *n, int which, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_tim *t = tim(n, which);
    uint64_t now = lp_now(n);
    lp_tim_advance(n, which, now);
    uint32_t reg = offset & ~3u;
    uint32_t w = lp_merge_write(word(t, reg), offset, size, value);
    switch (reg) {
    case 0x00:
        if (w & CR1_CEN && !(t->cr1 & CR1_CEN)) {
            t->tick = tick_at(t, now); /* the prescaler counter goes on from where it stopped */
        }
        t->cr1 = w & 0x3FFu;
        break;
    case 0x04: t->cr2 = w & 0xF8u; break;
    case 0x08: t->smcr = w & 0xFFF7u; break;
    case 0x0C: t->dier = w & 0x5F5Fu; break;
    case 0x10: t->sr &= w | ~SR_RC_W0; break;
    case 0x14:
        if (w & EGR_UG) {
            t->cnt = 0;
            t->phase = 0;
            t->tick = tick_at(t, now);
            update_event(t, 0);
        }
        t->sr |= (w & 0x1Eu) | (w & EGR_TG ? SR_TIF : 0u); /* CCxG, TG */
        break;
    case 0x18:
    case 0x1C:
        for (int i = 0; i < 4; i++) {
            t->ref[i] = (uint8_t)oc_ref(t, i); /* a mode change keeps the level OCxREF had */
        }
        t->ccmr[(reg - 0x18u) / 4u] = w & 0xFFFFu;
        break;
    case 0x20: t->ccer = w & 0xBBBBu; break;
    case 0x24: t->cnt = w & t->mask; break;
    case 0x28: t->psc = w & 0xFFFFu; break;
    case 0x2C:
        t->arr = w & t->mask;
        if (!(t->cr1 & CR1_ARPE)) {
            t->arr_active = t->arr;
        }
        break;
    case 0x34: case 0x38: case 0x3C: case 0x40: {
        int i = (int)((reg - 0x34u) / 4u);
        t->ccr[i] = w & t->mask;
        if (!preloaded(t, i)) {
            t->ccr_active[i] = t->ccr[i];
        }
        break;
    }
    case 0x48: t->dcr = w & 0x1F1Fu; break;
    case 0x4C: t->dmar = w & 0xFFFFu; break;
    case 0x50: t->or_ = w & 0x0CC0u; break;
    default: break;
    }
    changed(n, which, now);
}
