#include "lp_hid.h"

#include <assert.h>
#include <string.h>

size_t lp_hid_pack(uint8_t report[LP_HID_REPORT_SIZE], const uint8_t *stream, size_t len)
{
    assert(report != NULL && (stream != NULL || len == 0));
    size_t n = len < LP_HID_MAX_DATA ? len : LP_HID_MAX_DATA;
    report[0] = (uint8_t)n;
    if (n > 0) {
        memcpy(report + 1, stream, n);
    }
    memset(report + 1 + n, 0, LP_HID_MAX_DATA - n);
    return n;
}

lp_error lp_hid_unpack(const uint8_t report[LP_HID_REPORT_SIZE], const uint8_t **data, size_t *count)
{
    assert(report != NULL && data != NULL && count != NULL);
    if (report[0] > LP_HID_MAX_DATA) {
        *data = NULL;
        *count = 0;
        return LP_ERR_FRAMING;
    }
    *data = report + 1;
    *count = report[0];
    return LP_OK;
}
