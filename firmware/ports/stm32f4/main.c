/* The STM32F405/407 application: clock, timebase, panel drive, link, the portable core, then its
 * poll loop forever. The scan runs from the slot timer's interrupt (drive.c), the receive ring
 * from USART1's (link.c). */
#include "lp_core.h"
#include "stm32f4_port.h"

int main(void)
{
    lp_stm32_clock_init();
    lp_stm32_micros_init();
    lp_stm32_drive_init();
    lp_stm32_link_init();
    lp_core_init(); /* writes the boot flush 0x00 */
    lp_stm32_scan_start();
    for (;;) {
        lp_core_poll();
    }
}
