/* lp_port_flash_*: the update region is the record sector and the application slot, MCU sectors
 * 2-11 (RM0090 table 5), from the record sector (stm32f4_memory.ld's RECORD, 0x08008000) to the end
 * of flash. Region sector 0 = MCU sector 2 (16 KB, the record sector); region sectors 1... = MCU
 * sectors 3-11 (16, 64, 128 x 7 KB), the application slot at 0x0800C000 (APP). The bootloader's
 * sectors (0-1) are outside the region, so no message can erase them. The addresses come from the
 * linker (stm32f4_memory.ld), the one place that states the map. Shared by both programs: the
 * bootloader writes, the application reads the record (its INFO version). */
#include <string.h>

#include "lp_port.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"

#define FLASH_BASE 0x08000000u
#define REGION_BASE ((uint32_t)(uintptr_t)&lp_stm32_record_sector) /* MCU sector 2 */
#define SLOT_ADDRESS ((uint32_t)(uintptr_t)lp_stm32_app_vectors)    /* SPEC section 8: the image's load_address */
#define FLASH_END_1M 0x08100000u
#define MCU_SECTORS 12u

/* MCU sector k (0..11): its start address and size */
static uint32_t mcu_sector_start(uint32_t k)
{
    if (k <= 4u) {
        return FLASH_BASE + k * 0x4000u; /* sectors 0-3: 16 KB each, sector 4 starts at 64 KB */
    }
    return FLASH_BASE + (k - 4u) * 0x20000u; /* sector 5 at 128 KB, then 128 KB each */
}

static uint32_t mcu_sector_size(uint32_t k)
{
    return k < 4u ? 0x4000u : k == 4u ? 0x10000u : 0x20000u;
}

/* The MCU sector the region starts with (the record sector: stm32f4_memory.ld asserts that it is a
 * 16 KB sector of 1-3, so the division is exact). */
static uint32_t region_first_sector(void)
{
    return (REGION_BASE - FLASH_BASE) / 0x4000u;
}

size_t lp_port_flash_size(void)
{
    uint32_t end = FLASH_END_1M;
    if (!lp_stm32_emulated()) { /* QEMU maps no system memory: reading it there would fault */
        uint32_t kb = *(volatile uint16_t *)0x1FFF7A22u; /* F_SIZE */
        if (kb == 512u || kb == 1024u) {
            end = FLASH_BASE + kb * 1024u;
        }
    }
    return end - REGION_BASE;
}

bool lp_port_flash_sector(uint32_t index, uint32_t *offset, uint32_t *size)
{
    if (index >= MCU_SECTORS - region_first_sector()) {
        return false;
    }
    const uint32_t k = index + region_first_sector(), start = mcu_sector_start(k) - REGION_BASE, len = mcu_sector_size(k);
    if (start + len > lp_port_flash_size()) {
        return false; /* 512 KB parts end after sector 7 */
    }
    *offset = start;
    *size = len;
    return true;
}

uint32_t lp_port_slot_address(void)
{
    return SLOT_ADDRESS;
}

/* The MCU sector that starts exactly at this region offset, or -1. */
static int sector_at(uint32_t offset)
{
    uint32_t start, size;
    for (uint32_t i = 0; lp_port_flash_sector(i, &start, &size); i++) {
        if (start == offset) {
            return (int)(i + region_first_sector());
        }
    }
    return -1;
}

static bool range_ok(uint32_t offset, uint32_t len)
{
    size_t size = lp_port_flash_size();
    return offset <= size && len <= size - offset;
}

static int flash_wait(uint32_t timeout_us)
{
    uint32_t start = lp_port_micros();
    while (FLASH_IF->SR & FLASH_SR_BSY) {
        if (lp_port_micros() - start > timeout_us) {
            return -3;
        }
    }
    uint32_t sr = FLASH_IF->SR;
    FLASH_IF->SR = sr & (FLASH_SR_ERRORS | FLASH_SR_EOP); /* write 1 to clear */
    return (sr & FLASH_SR_ERRORS) ? -3 : 0;
}

static void flash_unlock(void)
{
    if (FLASH_IF->CR & FLASH_CR_LOCK) {
        FLASH_IF->KEYR = FLASH_KEY1;
        FLASH_IF->KEYR = FLASH_KEY2;
    }
    FLASH_IF->SR = FLASH_SR_ERRORS | FLASH_SR_EOP;
}

/* Locks the interface again and throws away what the caches held of the sectors just changed
 * (the ART caches are not coherent with erase and program; RM0090 3.5.2, and the vendor's HAL
 * flushes after an erase): the read-back verification must see the flash, not a stale line. The
 * caches can only be reset while disabled. */
static void flash_lock(void)
{
    FLASH_IF->CR = FLASH_CR_LOCK;
    const uint32_t acr = FLASH_IF->ACR;
    FLASH_IF->ACR = acr & ~(FLASH_ACR_ICEN | FLASH_ACR_DCEN);
    FLASH_IF->ACR = (acr & ~(FLASH_ACR_ICEN | FLASH_ACR_DCEN)) | FLASH_ACR_ICRST | FLASH_ACR_DCRST;
    FLASH_IF->ACR = acr & ~(FLASH_ACR_ICRST | FLASH_ACR_DCRST);
    dsb_isb();
}

/* Erases whole sectors: offset and offset + len must be sector boundaries (-2 otherwise). */
int lp_port_flash_erase(uint32_t offset, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    const uint32_t end = offset + len;
    if (sector_at(offset) < 0 || (end != lp_port_flash_size() && sector_at(end) < 0)) {
        return -2;
    }
    int rc = 0;
    flash_unlock();
    for (uint32_t at = offset; at < end && rc == 0;) {
        const int sector = sector_at(at);
        lp_port_watchdog_kick();
        FLASH_IF->CR = FLASH_CR_PSIZE_X32 | FLASH_CR_SER | ((uint32_t)sector << FLASH_CR_SNB_SHIFT);
        FLASH_IF->CR |= FLASH_CR_STRT;
        rc = flash_wait(4000000u); /* 128 KB at x32: 2 s max (DS8626 table 40) */
        at += mcu_sector_size((uint32_t)sector);
    }
    flash_lock();
    if (rc == 0) { /* verify: QEMU's flash interface does nothing, and says so here */
        for (uint32_t at = offset; at < end; at += 4u) {
            if (*(const volatile uint32_t *)(REGION_BASE + at) != 0xFFFFFFFFu) {
                return -4;
            }
        }
    }
    return rc;
}

int lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    int rc = 0;
    flash_unlock();
    /* Aligned words at x32, the rest byte by byte: x32 needs VDD 2.7-3.6 V (RM0090 3.6.2,
     * "Program/erase parallelism"; the board runs at 3.3 V) and takes as long per word as x8 per
     * byte (DS8626 table 40): four times the update speed. */
    uint32_t psize = ~0u;
    for (uint32_t i = 0; i < len && rc == 0;) {
        const uint32_t at = REGION_BASE + offset + i;
        const bool word = (at & 3u) == 0u && len - i >= 4u;
        const uint32_t want = word ? FLASH_CR_PSIZE_X32 : FLASH_CR_PSIZE_X8;
        if (want != psize) {
            FLASH_IF->CR = want | FLASH_CR_PG;
            psize = want;
        }
        if (word) {
            uint32_t value;
            memcpy(&value, data + i, 4u);
            *(volatile uint32_t *)at = value;
            i += 4u;
        } else {
            *(volatile uint8_t *)at = data[i];
            i++;
        }
        dsb_isb();
        rc = flash_wait(1000u);
    }
    flash_lock();
    if (rc == 0 && memcmp((const void *)(REGION_BASE + offset), data, len) != 0) {
        return -4;
    }
    return rc;
}

int lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    memcpy(data, (const void *)(REGION_BASE + offset), len);
    return 0;
}
