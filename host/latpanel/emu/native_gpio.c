/* GPIO ports A, B, C at 0x40020000 + 0x400 * n (RM0090 Rev 21 section 8, registers 8.4).
 *
 * Registers: MODER, OTYPER, OSPEEDR, PUPDR (reset values per port, 8.4.1-8.4.4: A 0xA8000000 /
 * 0x0C000000 / 0x64000000, B 0x00000280 / 0x000000C0 / 0x00000100, the others 0), IDR, ODR, BSRR
 * (write-only, reads 0; "If both BSx and BRx are set, BSx has priority", 8.4.7), LCKR (the
 * write 1 / write 0 / write 1 key sequence of 8.4.8 freezes the selected pins' configuration until
 * reset) and AFRL/AFRH.
 *
 * A pin's level is what drives it: ODR in output mode (MODER = 01), the connected timer channel's
 * output in alternate-function mode (MODER = 10, lp_gpio_connect_timer), nothing otherwise. Every
 * change of a driven level goes to the pin trace, also when a pin starts being driven at another
 * level than it last showed (a mode change); the trace has no "floating", so a pin that stops being
 * driven keeps its last traced level. A timer calls lp_gpio_refresh(pin, t) after its output may
 * have changed, with the exact time. IDR reads the driven level, else the level applied from
 * outside (lp_gpio_drive), else the pull (pull-up 1, pull-down and floating 0); analog pins read 0
 * (8.3.12). Open-drain outputs are traced at their ODR level (the board's drive pins are push-pull). */
#include <string.h>

#include "native.h"

enum { MODE_INPUT, MODE_OUTPUT, MODE_AF, MODE_ANALOG };
#define LCKK (1u << 16)

static const uint32_t RESET_VALUES[3][3] = {
    {0xA8000000u, 0x0C000000u, 0x64000000u}, /* MODER, OSPEEDR, PUPDR of port A */
    {0x00000280u, 0x000000C0u, 0x00000100u}, /* B */
    {0, 0, 0},
};

static uint32_t field_mask(uint32_t pins, unsigned width)
{
    uint32_t m = 0;
    for (unsigned p = 0; p < 16u; p++) {
        if (pins >> p & 1u) {
            m |= ((1u << width) - 1u) << (width * p);
        }
    }
    return m;
}

static unsigned mode(const lp_gpio *g, int pin) { return (g->moder >> (2 * pin)) & 3u; }

static int alternate(const lp_gpio *g, int pin)
{
    return mode(g, pin) == MODE_AF ? (int)((g->afr[pin >> 3] >> (4 * (pin & 7))) & 0xFu) : -1;
}

/* The level the chip drives on the pin, -1: none. */
static int driven(lp_native *n, const lp_gpio *g, int pin)
{
    unsigned m = mode(g, pin);
    if (m == MODE_OUTPUT) {
        return (int)((g->odr >> pin) & 1u);
    }
    if (m == MODE_AF && g->driver_af[pin] >= 0 && g->driver_af[pin] == alternate(g, pin)) {
        return lp_tim_channel_level(n, g->driver_tim[pin], g->driver_channel[pin]);
    }
    return -1;
}

void lp_gpio_refresh(lp_native *n, int port, int pin, uint64_t t_ps)
{
    lp_gpio *g = &n->gpio[port];
    int level = driven(n, g, pin);
    if (level >= 0 && level != g->level[pin]) {
        lp_trace_pin(n, port, pin, level, t_ps);
        g->level[pin] = (int8_t)level;
    }
}

static void refresh_all(lp_native *n, int port)
{
    uint64_t now = lp_now(n);
    for (int pin = 0; pin < 16; pin++) {
        lp_gpio_refresh(n, port, pin, now);
    }
}

void lp_gpio_reset(lp_native *n, int port)
{
    lp_gpio *g = &n->gpio[port];
    g->moder = RESET_VALUES[port][0];
    g->ospeedr = RESET_VALUES[port][1];
    g->pupdr = RESET_VALUES[port][2];
    g->otyper = g->odr = 0;
    g->afr[0] = g->afr[1] = 0;
    g->locked = g->lock_active = g->lckr = g->lock_step = 0;
    memset(g->level, -1, sizeof g->level);
    refresh_all(n, port);
}

/* Wiring, not state: what reset keeps (the board's connections). */
void lp_gpio_init(lp_native *n, int port)
{
    lp_gpio *g = &n->gpio[port];
    memset(g->external, -1, sizeof g->external);
    memset(g->driver_af, -1, sizeof g->driver_af);
}

void lp_gpio_connect_timer(lp_native *n, int port, int pin, int af, int which, int channel)
{
    lp_gpio *g = &n->gpio[port];
    g->driver_af[pin] = (int8_t)af;
    g->driver_tim[pin] = (int8_t)which;
    g->driver_channel[pin] = (int8_t)channel;
    lp_tim_connect_output(n, which, channel, port, pin);
}

void lp_gpio_drive(lp_native *n, int port, int pin, int level)
{
    n->gpio[port].external[pin] = (int8_t)(level < 0 ? -1 : level != 0);
}

static uint32_t idr(lp_native *n, const lp_gpio *g)
{
    uint32_t value = 0;
    for (int pin = 0; pin < 16; pin++) {
        int level = driven(n, g, pin);
        if (level < 0 && mode(g, pin) != MODE_ANALOG) {
            level = g->external[pin];
            if (level < 0) {
                level = ((g->pupdr >> (2 * pin)) & 3u) == 1u;
            }
        }
        value |= (uint32_t)(level > 0) << pin;
    }
    return value;
}

static uint32_t word(lp_native *n, const lp_gpio *g, uint32_t reg)
{
    switch (reg) {
    case 0x00: return g->moder;
    case 0x04: return g->otyper;
    case 0x08: return g->ospeedr;
    case 0x0C: return g->pupdr;
    case 0x10: return idr(n, g);
    case 0x14: return g->odr;
    case 0x1C: return g->lckr | (g->lock_active ? LCKK : 0u);
    case 0x20: return g->afr[0];
    case 0x24: return g->afr[1];
    default: return 0;
    }
}

uint32_t lp_gpio_read(lp_native *n, int port, uint32_t offset, uint32_t size)
{
    return lp_lane(word(n, &n->gpio[port], offset & ~3u), offset, size);
}

/* 8.4.8: WR LCKR[16] = 1 + LCKR[15:0]; WR 0 + same; WR 1 + same; then locked until reset. */
static void lock_key(lp_gpio *g, uint32_t w)
{
    if (g->lock_active) {
        return;
    }
    uint32_t pins = w & 0xFFFFu;
    int key = (w & LCKK) != 0;
    int expected = g->lock_step != 1u;
    if (key == expected && (g->lock_step == 0u || pins == g->lckr)) {
        g->lckr = pins;
        if (++g->lock_step == 3u) {
            g->locked = pins;
            g->lock_active = 1;
            g->lock_step = 0;
        }
    } else {
        g->lock_step = 0;
        g->lckr = pins;
    }
}

void lp_gpio_write(lp_native *n, int port, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_gpio *g = &n->gpio[port];
    uint32_t reg = offset & ~3u;
    if (reg == 0x14 || reg == 0x18) {
        uint32_t odr;
        if (reg == 0x18) { /* BSRR: unwritten lanes are 0, i.e. no action; set after reset: BSx wins */
            uint32_t w = lp_merge_write(0, offset, size, value);
            odr = ((g->odr & ~(w >> 16)) | w) & 0xFFFFu;
        } else {
            odr = lp_merge_write(g->odr, offset, size, value) & 0xFFFFu;
        }
        uint32_t changed = odr ^ g->odr;
        g->odr = odr;
        uint64_t now = lp_now(n);
        for (int pin = 0; changed >> pin; pin++) { /* ODR sets only output pins' levels */
            if (changed >> pin & 1u) {
                lp_gpio_refresh(n, port, pin, now);
            }
        }
        return;
    }
    uint32_t w = lp_merge_write(word(n, g, reg), offset, size, value);
    uint32_t keep2 = field_mask(g->locked, 2);
    switch (reg) {
    case 0x00: g->moder = (g->moder & keep2) | (w & ~keep2); break;
    case 0x04: g->otyper = (g->otyper & g->locked) | (w & ~g->locked & 0xFFFFu); break;
    case 0x08: g->ospeedr = (g->ospeedr & keep2) | (w & ~keep2); break;
    case 0x0C: g->pupdr = (g->pupdr & keep2) | (w & ~keep2); break;
    case 0x1C: lock_key(g, w); break;
    case 0x20:
    case 0x24: {
        unsigned half = (reg - 0x20u) / 4u;
        uint32_t keep4 = field_mask((g->locked >> (8 * half)) & 0xFFu, 4);
        g->afr[half] = (g->afr[half] & keep4) | (w & ~keep4);
        break;
    }
    default: break;
    }
    refresh_all(n, port);
}
