#include "lp_cobs.h"

#include <assert.h>

size_t lp_cobs_max_encoded(size_t n) { return LP_COBS_MAX_ENCODED(n); }

/* Reserves the slot for the next block's code byte. */
static void open_block(lp_cobs_encoder *e)
{
    if (e->pos >= e->cap) {
        e->overflow = true;
        return;
    }
    e->code_pos = e->pos++;
    e->code = 1;
}

void lp_cobs_encoder_init(lp_cobs_encoder *e, uint8_t *out, size_t cap)
{
    assert(e != NULL && (out != NULL || cap == 0));
    e->out = out;
    e->cap = cap;
    e->pos = 0;
    e->code_pos = 0;
    e->code = 1;
    e->overflow = false;
    open_block(e);
}

void lp_cobs_encoder_put(lp_cobs_encoder *e, const uint8_t *data, size_t len)
{
    assert(data != NULL || len == 0);
    for (size_t i = 0; i < len && !e->overflow; i++) {
        uint8_t byte = data[i];
        if (byte == 0) {
            e->out[e->code_pos] = e->code;
            open_block(e);
            continue;
        }
        if (e->pos >= e->cap) {
            e->overflow = true;
            break;
        }
        e->out[e->pos++] = byte;
        if (++e->code == 0xFF) {
            /* A full block has no implied zero after it; the next byte starts a new block. */
            e->out[e->code_pos] = 0xFF;
            open_block(e);
        }
    }
}

size_t lp_cobs_encoder_finish(lp_cobs_encoder *e)
{
    if (e->overflow) {
        return 0;
    }
    e->out[e->code_pos] = e->code;
    return e->pos;
}

size_t lp_cobs_encode(const uint8_t *data, size_t len, uint8_t *out, size_t cap)
{
    lp_cobs_encoder e;
    lp_cobs_encoder_init(&e, out, cap);
    lp_cobs_encoder_put(&e, data, len);
    return lp_cobs_encoder_finish(&e);
}
