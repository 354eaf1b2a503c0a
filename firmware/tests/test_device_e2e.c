/* End to end on the host port with the real display (lp_display.c and the host drive): the
 * handshake and one frame through the protocol core, scanned until it reaches the LEDs, then the
 * CREDIT naming it. With --firmware PATH: the host firmware executable itself, HELLO on its stdin
 * and INFO on its stdout. */
#define _DEFAULT_SOURCE

#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include "lp_core.h"
#include "lp_crc32.h"
#include "lp_decoder.h"
#include "lp_device.h"
#include "lp_display.h"
#include "lp_frames.h"
#include "lp_host.h"
#include "lp_host_drive.h"
#include "lp_layout.h"
#include "lp_messages.h"
#include "lp_packet.h"
#include "lp_port.h"
#include "lp_test.h"

static uint8_t wire[LP_WIRE_MAX(LP_DEVICE_MAX_PAYLOAD)];
static lp_decoder dec;
static uint8_t storage[LP_MAX_PACKET(1024)];
static uint16_t seq = 1;

static void send_msg(const lp_msg *m)
{
    size_t n = lp_msg_encode_packet(m, seq++, wire, sizeof wire);
    CHECK(n > 0 && lp_host_pipe_send(wire, n) == n);
}

static bool next_reply(lp_msg *r)
{
    uint8_t b;
    while (lp_host_pipe_recv(&b, 1) == 1) {
        if (lp_decoder_push(&dec, b) == LP_DEC_PACKET) {
            const lp_packet *p = lp_decoder_packet(&dec);
            CHECK(lp_msg_decode(p->type, p->payload, p->payload_len, r) == LP_OK);
            return true;
        }
    }
    return false;
}

/* Runs the scan engine for ns of virtual time, polling the core between slots like main.c. */
static void run(uint64_t ns)
{
    uint64_t end = lp_host_drive_now_ns() + ns;
    while (lp_host_drive_now_ns() < end) {
        lp_host_drive_wait_idle();
        lp_core_scan_step();
        if (!lp_port_oe_busy()) {
            lp_host_drive_advance(1000);
        }
        lp_host_clock_set_us((uint32_t)(lp_host_drive_now_ns() / 1000u));
        lp_core_poll();
    }
}

static int in_process(void)
{
    lp_host_set_link_pipe();
    lp_host_drive_reset(48);
    lp_host_clock_virtual(0);
    lp_core_init();
    lp_decoder_init(&dec, storage, sizeof storage);
    lp_msg m = {.type = LP_TYPE_HELLO};
    m.hello.host_version = 1;
    send_msg(&m);
    run(100000);
    lp_msg r;
    CHECK(next_reply(&r) && r.type == LP_TYPE_INFO);
    CHECK(r.info.layout_id == LP_LAYOUT_ID && r.info.board_id == 1 && r.info.frame_buffers == LP_FRAME_BUFFERS);
    static uint8_t frame[LP_FRAME_BYTES];
    for (size_t i = 0; i < sizeof frame; i++) {
        frame[i] = (uint8_t)(i * 5u);
    }
    uint32_t per = (LP_DEVICE_MAX_PAYLOAD - 7) / 3;
    for (uint32_t c = 0; c < LP_CELLS_TOTAL; c += per) {
        uint32_t n = LP_CELLS_TOTAL - c < per ? LP_CELLS_TOTAL - c : per;
        lp_msg d = {.type = LP_TYPE_FRAME_DATA};
        d.frame_data.frame_id = 42;
        d.frame_data.format = LP_PIXEL_RGB888;
        d.frame_data.offset = c;
        d.frame_data.data = frame + 3 * c;
        d.frame_data.data_len = 3 * n;
        send_msg(&d);
    }
    uint32_t crc = lp_crc32_update(0, frame, sizeof frame);
    lp_msg p = {.type = LP_TYPE_PRESENT};
    p.present.frame_id = 42;
    p.present.cells = LP_CELLS_TOTAL;
    p.present.frame_crc = crc;
    send_msg(&p);
    /* Long enough for a couple of refreshes at any timing the layout gives. */
    run(200000000ull);
    CHECK(next_reply(&r) && r.type == LP_TYPE_ACK && r.ack.frame_id == 42 && r.ack.credits == LP_FRAME_BUFFERS);
    bool shown = false;
    while (next_reply(&r)) {
        shown |= r.type == LP_TYPE_CREDIT && r.credit.shown_frame_id == 42 && r.credit.shown_frame_crc == crc;
    }
    CHECK(shown);
    lp_msg_stats st;
    lp_device_stats(&st);
    CHECK(st.frames_received == 1 && st.frames_shown >= 1 && st.shown_frame_id == 42 && st.naks_sent == 0);
    CHECK(st.refresh_hz_x100 > 0 && st.bit_depth > 0);
    lp_host_drive_counts counts;
    lp_host_drive_get_counts(&counts);
    CHECK(counts.violations == 0 && counts.latches > 0 && counts.lit_ns > 0);
    return lp_test_failures ? 1 : 0;
}

/* The executable: its first output byte is the boot flush, then INFO answers HELLO. */
static int firmware(const char *path)
{
    int in[2], out[2];
    CHECK(pipe(in) == 0 && pipe(out) == 0);
    pid_t pid = fork();
    if (pid == 0) {
        dup2(in[0], 0);
        dup2(out[1], 1);
        close(in[1]);
        close(out[0]);
        execl(path, path, (char *)NULL);
        _exit(127);
    }
    close(in[0]);
    close(out[1]);
    lp_msg m = {.type = LP_TYPE_HELLO};
    m.hello.host_version = 1;
    size_t n = lp_msg_encode_packet(&m, 1, wire, sizeof wire);
    CHECK(write(in[1], wire, n) == (ssize_t)n);
    lp_decoder_init(&dec, storage, sizeof storage);
    uint8_t buf[256];
    bool info = false, first = true, flush = false;
    alarm(10); /* a hung firmware fails the test instead of hanging ctest */
    while (!info) {
        ssize_t got = read(out[0], buf, sizeof buf);
        if (got <= 0) {
            break;
        }
        for (ssize_t i = 0; i < got; i++) {
            if (first) {
                flush = buf[i] == 0;
                first = false;
            }
            if (lp_decoder_push(&dec, buf[i]) == LP_DEC_PACKET) {
                const lp_packet *p = lp_decoder_packet(&dec);
                lp_msg r;
                info = p->type == LP_TYPE_INFO && lp_msg_decode(p->type, p->payload, p->payload_len, &r) == LP_OK &&
                       r.info.layout_id == LP_LAYOUT_ID;
            }
        }
    }
    alarm(0);
    CHECK(flush && info);
    close(in[1]); /* end of input: the firmware exits */
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid && WIFEXITED(status) && WEXITSTATUS(status) == 0);
    close(out[0]);
    return lp_test_failures ? 1 : 0;
}

int main(int argc, char **argv)
{
    if (argc == 3 && strcmp(argv[1], "--firmware") == 0) {
        return firmware(argv[2]);
    }
    return in_process();
}
