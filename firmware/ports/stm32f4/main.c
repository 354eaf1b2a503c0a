/* The STM32F405/407 application: clock, timebase, panel drive, the links (USART1, USB), the
 * portable core, then its poll loop forever. The scan runs from the slot timer's interrupt
 * (drive.c), the receive ring from USART1's DMA (link.c); USB's events are delivered from the loop
 * (usb_otg_fs.c), the two links merged by links.c; between interrupts with nothing to do the core
 * sleeps. */
#include "lp_core.h"
#include "stm32f4_port.h"

/* Sleeps until the next interrupt when the poll left nothing to do: everything a poll starts it
 * finishes, except received bytes beyond its per-poll share (still in the ring, so no sleep), and
 * what an interrupt brings (the scan taking a converted frame; a byte under QEMU) ends the sleep.
 * The scan's slot interrupt comes at least once a slot, for as long as the application runs
 * (drive.c keeps it going with dark idle steps): bytes the DMA puts in the ring meanwhile, and the
 * poll's timed work (blank timeout, the walk pattern, the watchdog kick), are at most one slot
 * late. Interrupts are masked across the check, so one that comes after it still wakes the WFI: a
 * pending interrupt ends WFI even with PRIMASK set (ARMv7-M ARM B1.5.19), and is taken at the
 * cpsie. Why sleep at all: the busy poll read TIM2 and kicked the IWDG about 500 times per
 * millisecond for nothing, bus traffic and power. USB: the OTG_FS interrupt's handler masks its
 * line and leaves lp_stm32_usb_attention set (usb_otg_fs.c), and so does a USB read that gave
 * bytes (links.c: more may wait in the USB core's slots); then the USB events are delivered here,
 * in the main loop's context (lp_usb_dcd.h), instead of the sleep. One flag, checked where the
 * sleep is decided: the idle loop runs this at every scan slot. */
static void idle(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
    if (lp_stm32_usb_attention) {
        __asm__ volatile("cpsie i" ::: "memory");
        lp_stm32_usb_poll(); /* and no sleep: the core reads what the events brought */
        return;
    }
    if (!lp_stm32_link_rx_pending()) {
        __asm__ volatile("dsb\n wfi" ::: "memory");
    }
    __asm__ volatile("cpsie i" ::: "memory");
}

int main(void)
{
    lp_stm32_clock_init();
    lp_stm32_micros_init();
    lp_stm32_drive_init();
    lp_stm32_link_init();
    lp_core_init(); /* writes the boot flush 0x00 (to USART1: no USB host has sent yet) */
    lp_stm32_scan_start();
    lp_stm32_usb_init(); /* connects last, with the panel running: the host may enumerate now */
    for (;;) {
        lp_core_poll();
#ifdef LP_STM32_TEST_POLL_STALL
        /* tests only (tests/test_firmware_qemu.py): a main loop that falls behind the link, as
         * TCG's stalls made it, so that the receive ring fills */
        for (volatile uint32_t i = 0; i < (uint32_t)(LP_STM32_TEST_POLL_STALL); i++) {
        }
#endif
        idle();
    }
}
