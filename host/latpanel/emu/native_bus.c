/* The C models' side of the machine (native.h): time, the delivery of their changes in time order,
 * the hand-over to the machine (latpanel/emu/machine.py) when a Python model's change or the run's
 * end is due, the pin trace buffer, and the Unicorn MMIO callbacks, which do per access what the
 * machine's _mmio_read/_mmio_write do for a Python model: time up to the counted cycles, the
 * changes due before the access delivered first, the model brought to now, the access, then the
 * model's next event and change (a sooner event moves the run's end forward). */
#include <string.h>

#include "native.h"

uint64_t lp_ceil_div(uint64_t a, uint64_t b) { return a / b + (a % b != 0); }

uint32_t lp_merge_write(uint32_t old, uint32_t offset, uint32_t size, uint32_t value)
{
    unsigned shift = (offset & 3u) * 8u;
    uint32_t mask = (size >= 4u ? 0xFFFFFFFFu : ((1u << (8u * size)) - 1u)) << shift;
    return (old & ~mask) | ((value << shift) & mask);
}

uint32_t lp_lane(uint32_t word, uint32_t offset, uint32_t size)
{
    uint32_t v = word >> ((offset & 3u) * 8u);
    return size >= 4u ? v : v & ((1u << (8u * size)) - 1u);
}

uint64_t lp_now(lp_native *n)
{
    lp_native_shared *s = &n->s;
    if (s->cycles != NULL) { /* as the machine's _sync */
        uint64_t c = *s->cycles;
        s->now_ps += (c - s->counted) * s->cycle_ps;
        s->counted = c;
    }
    return s->now_ps;
}

void lp_irq(lp_native *n, int number, int level)
{
    level = level != 0;
    if (number >= 0 && number < 128 && n->irq_level[number] != level) {
        n->irq_level[number] = level;
        if (n->cpu.attached) { /* the NVIC (native_scs.c) */
            lp_nvic_level(n, 16 + number, level);
            if (level) { /* a line going low pends nothing: the run goes on */
                lp_stop_soon(n);
            }
        } else if (n->s.irq != NULL) { /* the tests' fake machine records it */
            n->s.irq(number, level);
        }
    }
}

void lp_stop_soon(lp_native *n)
{
    n->s.horizon_ps = n->s.now_ps; /* as the machine's stop_soon */
    if (n->s.limit != NULL) {
        *n->s.limit = 0;
    }
}

void lp_fault(lp_native *n, const char *message)
{
    if (n->s.fault_message[0] == '\0') { /* the first one is the cause */
        strncpy(n->s.fault_message, message, LP_FAULT_BYTES - 1u);
    }
    if (n->s.fault != NULL) {
        n->s.fault();
    }
}

/* Room for `entries` entries and `bits` bits, asking the machine to drain the buffer when full. */
static int trace_room(lp_native *n, uint64_t bits)
{
    lp_native_shared *s = &n->s;
    if (s->trace_count < LP_TRACE_ENTRIES && s->trace_bits + bits <= LP_TRACE_BITS) {
        return 1;
    }
    if (s->trace_full != NULL) {
        s->trace_full();
    }
    if (s->trace_count < LP_TRACE_ENTRIES && s->trace_bits + bits <= LP_TRACE_BITS) {
        return 1;
    }
    s->trace_lost++;
    return 0;
}

void lp_trace_pin(lp_native *n, int port, int pin, int level, uint64_t t_ps)
{
    if (!trace_room(n, 0)) {
        return;
    }
    lp_trace_entry *e = &n->s.trace[n->s.trace_count++];
    memset(e, 0, sizeof *e);
    e->t_ps = t_ps;
    e->kind = LP_TRACE_PIN;
    e->port = (uint32_t)port;
    e->pin = (uint32_t)pin;
    e->level = (uint32_t)(level != 0);
}

void lp_trace_shift(lp_native *n, const uint8_t *data, uint32_t nbytes, int lsb_first, uint64_t t0_ps,
                    uint64_t ps_per_bit)
{
    uint64_t nbits = (uint64_t)nbytes * 8u;
    if (!trace_room(n, nbits)) {
        return;
    }
    lp_native_shared *s = &n->s;
    lp_trace_entry *e = &s->trace[s->trace_count++];
    memset(e, 0, sizeof *e);
    e->t_ps = t0_ps;
    e->ps_per_bit = ps_per_bit;
    e->kind = LP_TRACE_SHIFT;
    e->offset = (uint32_t)s->trace_bits;
    e->nbits = (uint32_t)nbits;
    uint8_t *out = &s->bits[s->trace_bits];
    for (uint32_t j = 0; j < nbytes; j++) {
        for (unsigned k = 0; k < 8u; k++) {
            out[8u * j + k] = (uint8_t)((data[j] >> (lsb_first ? k : 7u - k)) & 1u);
        }
    }
    s->trace_bits += nbits;
}

/* ---- one interface over the models */

static int clocked(int model) { return model >= LP_TIM2; } /* the GPIO ports change only when written */

void lp_model_reset(lp_native *n, int model)
{
    switch (model) {
    case LP_GPIOA: case LP_GPIOB: case LP_GPIOC: lp_gpio_reset(n, model - LP_GPIOA); break;
    case LP_TIM2: case LP_TIM3: lp_tim_reset(n, model - LP_TIM2); break;
    case LP_SPI1: lp_spi_reset(n); break;
    case LP_DMA2: lp_dma_reset(n); break;
    case LP_IWDG: lp_iwdg_reset(n); break;
    case LP_USART1: lp_usart_reset(n); break;
    case LP_SCS: lp_scs_reset(n); break;
    case LP_OTG_FS: lp_otg_reset(n); break;
    default: break;
    }
}

static void advance(lp_native *n, int model, uint64_t t)
{
    switch (model) {
    case LP_TIM2: case LP_TIM3: lp_tim_advance(n, model - LP_TIM2, t); break;
    case LP_SPI1: lp_spi_advance(n, t); break;
    case LP_DMA2: lp_dma_advance(n, t); break;
    case LP_IWDG: lp_iwdg_advance(n, t); break;
    case LP_USART1: lp_usart_advance(n, t); break;
    case LP_SCS: lp_scs_advance(n, t); break;
    case LP_OTG_FS: lp_otg_advance(n, t); break;
    default: break;
    }
}

static uint64_t next_change(lp_native *n, int model)
{
    switch (model) {
    case LP_TIM2: case LP_TIM3: return lp_tim_next_change(n, model - LP_TIM2);
    case LP_SPI1: return lp_spi_next_change(n);
    case LP_DMA2: return lp_dma_next_change(n);
    case LP_IWDG: return lp_iwdg_next_event(n);
    case LP_USART1: return lp_usart_next_change(n);
    case LP_SCS: return lp_scs_next_event(n); /* SysTick pends: nothing else changes by itself */
    default: return LP_NEVER;
    }
}

static uint64_t next_event(lp_native *n, int model)
{
    switch (model) {
    case LP_TIM2: case LP_TIM3: return lp_tim_next_event(n, model - LP_TIM2);
    case LP_SPI1: return lp_spi_next_event(n);
    case LP_DMA2: return lp_dma_next_event(n);
    case LP_IWDG: return lp_iwdg_next_event(n);
    case LP_USART1: return lp_usart_next_event(n);
    case LP_SCS: return lp_scs_next_event(n);
    default: return LP_NEVER;
    }
}

static uint32_t model_read(lp_native *n, int model, uint32_t offset, uint32_t size)
{
    switch (model) {
    case LP_GPIOA: case LP_GPIOB: case LP_GPIOC: return lp_gpio_read(n, model - LP_GPIOA, offset, size);
    case LP_TIM2: case LP_TIM3: return lp_tim_read(n, model - LP_TIM2, offset, size);
    case LP_SPI1: return lp_spi_read(n, offset, size);
    case LP_DMA2: return lp_dma_read(n, offset, size);
    case LP_IWDG: return lp_iwdg_read(n, offset, size);
    case LP_USART1: return lp_usart_read(n, offset, size);
    case LP_SCS: return lp_scs_read(n, offset, size);
    case LP_OTG_FS: return lp_otg_read(n, offset, size);
    default: return 0;
    }
}

static void model_write(lp_native *n, int model, uint32_t offset, uint32_t size, uint32_t value)
{
    switch (model) {
    case LP_GPIOA: case LP_GPIOB: case LP_GPIOC: lp_gpio_write(n, model - LP_GPIOA, offset, size, value); break;
    case LP_TIM2: case LP_TIM3: lp_tim_write(n, model - LP_TIM2, offset, size, value); break;
    case LP_SPI1: lp_spi_write(n, offset, size, value); break;
    case LP_DMA2: lp_dma_write(n, offset, size, value); break;
    case LP_IWDG: lp_iwdg_write(n, offset, size, value); break;
    case LP_USART1: lp_usart_write(n, offset, size, value); break;
    case LP_SCS: lp_scs_write(n, offset, size, value); break;
    case LP_OTG_FS: lp_otg_write(n, offset, size, value); break;
    default: break;
    }
}

/* ---- scheduling */

static void set_limit(lp_native *n)
{
    lp_native_shared *s = &n->s;
    if (s->limit != NULL) { /* as the machine's _set_limit */
        uint64_t ahead = s->horizon_ps > s->now_ps ? s->horizon_ps - s->now_ps : 0u;
        *s->limit = s->counted + lp_ceil_div(ahead, s->cycle_ps);
    }
}

/* The models' earliest change and event again; an event sooner than the run's end moves it. */
static void schedule(lp_native *n)
{
    uint64_t change = LP_NEVER, event = LP_NEVER;
    for (int m = LP_TIM2; m < LP_MODELS; m++) {
        uint64_t c = next_change(n, m), e = next_event(n, m);
        change = c < change ? c : change;
        event = e < event ? e : event;
    }
    n->s.native_due_ps = change;
    n->s.native_event_ps = event;
    if (event < n->s.horizon_ps) {
        n->s.horizon_ps = event;
        set_limit(n);
    }
}

/* Every C model's changes up to t, in time order across them (as the machine does across all). */
static void deliver(lp_native *n, uint64_t t)
{
    for (;;) {
        int first = -1;
        uint64_t at = LP_NEVER;
        for (int m = LP_TIM2; m < LP_MODELS; m++) {
            uint64_t c = next_change(n, m);
            if (c < at) {
                at = c;
                first = m;
            }
        }
        if (first < 0 || at > t) {
            break;
        }
        advance(n, first, at);
        if (next_change(n, first) <= at) { /* a model brought to its change has it behind it */
            lp_fault(n, "a C peripheral model did not move past its own change (a model's bug)");
            break;
        }
    }
    schedule(n);
}

/* ---- what the machine calls (latpanel/emu/native.py) */

uint64_t lp_native_bytes(void) { return sizeof(lp_native); }
uint64_t lp_native_shared_bytes(void) { return sizeof(lp_native_shared); }

void lp_native_init(lp_native *n)
{
    memset(n, 0, sizeof *n);
    n->s.horizon_ps = n->s.py_due_ps = n->s.native_due_ps = n->s.native_event_ps = LP_NEVER;
    n->s.cycle_ps = 1;
    for (int m = 0; m < LP_MODELS; m++) {
        n->mmio[m].n = n;
        n->mmio[m].model = m;
    }
    for (int port = 0; port < 3; port++) {
        lp_gpio_init(n, port);
    }
    lp_tim_init(n, 0);
    lp_tim_init(n, 1);
}

void lp_native_reset(lp_native *n, int model)
{
    lp_model_reset(n, model);
    schedule(n);
}

uint32_t lp_native_read(lp_native *n, int model, uint32_t offset, uint32_t size)
{
    uint32_t v = model_read(n, model, offset, size);
    schedule(n);
    return v;
}

void lp_native_write(lp_native *n, int model, uint32_t offset, uint32_t size, uint32_t value)
{
    model_write(n, model, offset, size, value);
    schedule(n);
}

/* One model brought to t (the fake machine of the tests moves each model itself). */
void lp_native_advance_model(lp_native *n, int model, uint64_t t)
{
    advance(n, model, t);
    schedule(n);
}

uint64_t lp_native_next_change(lp_native *n, int model) { return next_change(n, model); }
uint64_t lp_native_next_event(lp_native *n, int model) { return next_event(n, model); }

/* Every model's changes up to t in time order (the machine's delivery). */
void lp_native_deliver(lp_native *n, uint64_t t) { deliver(n, t); }

void lp_native_schedule(lp_native *n) { schedule(n); }

/* The user data of a model's MMIO callbacks. */
void *lp_native_mmio_context(lp_native *n, int model) { return &n->mmio[model]; }

/* ---- the Unicorn MMIO callbacks (uc_cb_mmio_read_t, uc_cb_mmio_write_t of unicorn.h) */

static void before_access(lp_native *n, int model)
{
    lp_native_shared *s = &n->s;
    uint64_t now = lp_now(n);
    if ((now >= s->horizon_ps || now >= s->py_due_ps) && s->catch_up != NULL) {
        s->catch_up(); /* the machine delivers everyone's changes, the C models' included */
    } else if (now >= s->native_due_ps) {
        deliver(n, now);
    }
    if (clocked(model)) {
        advance(n, model, s->now_ps);
    }
    s->accesses++;
}

uint64_t lp_mmio_read(void *uc, uint64_t offset, unsigned size, void *user)
{
    (void)uc;
    lp_mmio_context *c = user;
    before_access(c->n, c->model);
    uint32_t v = model_read(c->n, c->model, (uint32_t)offset, size);
    schedule(c->n);
    return v;
}

void lp_mmio_write(void *uc, uint64_t offset, unsigned size, uint64_t value, void *user)
{
    (void)uc;
    lp_mmio_context *c = user;
    before_access(c->n, c->model);
    model_write(c->n, c->model, (uint32_t)offset, size, (uint32_t)value);
    schedule(c->n);
    if (c->model == LP_SCS) {
        lp_stop_soon(c->n); /* enables, pends, priorities: an exception may be due at once */
    }
}

