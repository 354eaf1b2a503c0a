/* The host port's board id, clock, flash, reset and watchdog. */
#define _POSIX_C_SOURCE 200809L

#include <stdio.h>
#include <string.h>
#include <time.h>

#include "lp_host.h"
#include "lp_port.h"
#include "lp_protocol.h"

uint16_t lp_port_board_id(void) { return LP_BOARD_HOST; }

/* ---- clock ---- */

static bool monotonic;
static uint32_t virtual_us;
static struct timespec mono_start;

void lp_host_clock_virtual(uint32_t start_us)
{
    monotonic = false;
    virtual_us = start_us;
}

void lp_host_clock_monotonic(void)
{
    monotonic = true;
    clock_gettime(CLOCK_MONOTONIC, &mono_start);
}

void lp_host_clock_set_us(uint32_t us) { virtual_us = us; }
void lp_host_clock_advance_us(uint32_t us) { virtual_us += us; }

uint32_t lp_port_micros(void)
{
    if (!monotonic) {
        return virtual_us;
    }
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    int64_t us = (int64_t)(t.tv_sec - mono_start.tv_sec) * 1000000 + (t.tv_nsec - mono_start.tv_nsec) / 1000;
    return (uint32_t)us; /* wraps at 2^32 like the hardware timer */
}

/* ---- flash: NOR semantics (erase sets 0xFF, a write only clears bits), so code written against
 * it behaves as on the STM32; the sector sizes of the STM32F4's sectors 1-11 (lp_host.h) ---- */

static const uint32_t sector_kb[LP_HOST_FLASH_SECTORS] = {16, 16, 16, 64, 128, 128, 128, 128, 128, 128, 128};

static uint8_t flash_ram[LP_HOST_FLASH_SIZE];
static bool flash_ready;
static FILE *flash_fp;

static void flash_init(void)
{
    if (!flash_ready) {
        memset(flash_ram, 0xFF, sizeof flash_ram);
        flash_ready = true;
    }
}

void lp_host_flash_clear(void)
{
    memset(flash_ram, 0xFF, sizeof flash_ram);
    flash_ready = true;
}

/* Every change reaches the file (the kernel) before the call returns: a killed simulator process
 * is a power cut, and what it leaves in the file is what a board would keep. */
static int flash_sync(uint32_t offset, uint32_t len)
{
    if (flash_fp == NULL) {
        return 0;
    }
    if (fseek(flash_fp, (long)offset, SEEK_SET) != 0 ||
        fwrite(flash_ram + offset, 1, len, flash_fp) != len || fflush(flash_fp) != 0) {
        return -1;
    }
    return 0;
}

int lp_host_flash_file(const char *path)
{
    flash_init();
    if (flash_fp != NULL) {
        fclose(flash_fp);
        flash_fp = NULL;
    }
    if (path == NULL) {
        memset(flash_ram, 0xFF, sizeof flash_ram); /* the RAM flash starts erased, not as the file's copy */
        return 0;
    }
    FILE *fp = fopen(path, "r+b");
    if (fp == NULL) {
        fp = fopen(path, "w+b");
    }
    if (fp == NULL) {
        return -1;
    }
    memset(flash_ram, 0xFF, sizeof flash_ram);
    size_t got = fread(flash_ram, 1, sizeof flash_ram, fp);
    if (got == sizeof flash_ram && fgetc(fp) != EOF) {
        fclose(fp); /* not a flash file of this board: refuse rather than truncate someone's file */
        memset(flash_ram, 0xFF, sizeof flash_ram);
        return -1;
    }
    flash_fp = fp;
    if (got < sizeof flash_ram) { /* a short file reads as erased past its end: make it whole */
        return flash_sync((uint32_t)got, (uint32_t)(LP_HOST_FLASH_SIZE - got));
    }
    return 0;
}

size_t lp_port_flash_size(void) { return LP_HOST_FLASH_SIZE; }

bool lp_port_flash_sector(uint32_t index, uint32_t *offset, uint32_t *size)
{
    if (index >= LP_HOST_FLASH_SECTORS) {
        return false;
    }
    uint32_t at = 0;
    for (uint32_t i = 0; i < index; i++) {
        at += sector_kb[i] * 1024u;
    }
    *offset = at;
    *size = sector_kb[index] * 1024u;
    return true;
}

static bool in_range(uint32_t offset, uint32_t len)
{
    return offset <= LP_HOST_FLASH_SIZE && len <= LP_HOST_FLASH_SIZE - offset;
}

static bool on_boundary(uint32_t at)
{
    uint32_t off = 0, size = 0;
    for (uint32_t i = 0; lp_port_flash_sector(i, &off, &size); i++) {
        if (off == at) {
            return true;
        }
    }
    return at == LP_HOST_FLASH_SIZE;
}

int lp_port_flash_erase(uint32_t offset, uint32_t len)
{
    flash_init();
    if (!in_range(offset, len)) {
        return -1;
    }
    if (!on_boundary(offset) || !on_boundary(offset + len)) {
        return -2; /* as the STM32F4 port: whole sectors only */
    }
    memset(flash_ram + offset, 0xFF, len);
    return flash_sync(offset, len);
}

int lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len)
{
    flash_init();
    if (!in_range(offset, len)) {
        return -1;
    }
    int ok = 0;
    for (uint32_t i = 0; i < len; i++) {
        flash_ram[offset + i] &= data[i];
        ok |= flash_ram[offset + i] != data[i]; /* needed a 0 -> 1: not erased */
    }
    return flash_sync(offset, len) != 0 || ok ? -1 : 0;
}

int lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len)
{
    flash_init();
    if (!in_range(offset, len)) {
        return -1;
    }
    memcpy(data, flash_ram + offset, len);
    return 0;
}

uint32_t lp_port_slot_address(void) { return 0; /* SPEC: the host port loads no address */ }

/* ---- reset, bootloader hand-over, watchdog ---- */

static void (*reset_fn)(void);
static unsigned resets, kicks;
/* The STM32F4 keeps the request in a RAM word that a reset keeps and a power cut loses: here it
 * is process memory, which a killed simulator loses the same way. */
static bool boot_request, start_request;
static int has_bootloader_override = -1;

void lp_host_on_reset(void (*fn)(void)) { reset_fn = fn; }
unsigned lp_host_reset_count(void) { return resets; }
unsigned lp_host_watchdog_kicks(void) { return kicks; }

void lp_port_reset(void)
{
    resets++;
    if (reset_fn != NULL) {
        reset_fn();
    }
}

void lp_port_watchdog_kick(void) { kicks++; }

void lp_host_set_has_bootloader(int value) { has_bootloader_override = value; }

bool lp_port_has_bootloader(void)
{
    return has_bootloader_override >= 0 ? has_bootloader_override != 0 : flash_fp != NULL;
}

void lp_port_reset_to_bootloader(void)
{
    boot_request = true;
    lp_port_reset();
}

bool lp_port_take_boot_request(void)
{
    bool was = boot_request;
    boot_request = false;
    return was;
}

void lp_port_start_application(void) { start_request = true; }

bool lp_host_take_start_request(void)
{
    bool was = start_request;
    start_request = false;
    return was;
}
