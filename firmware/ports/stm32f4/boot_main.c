/* The bootloader in sector 0: the chip's reset vector. It decides before it touches any
 * peripheral: when no ENTER_BOOTLOADER request is pending and the slot holds an image that passes
 * its checks (lp_boot_should_start_application), it hands over to the application at once;
 * otherwise it brings up the clock, TIM2, USART1 and USB (CDC-ACM only, "latpanel bootloader":
 * usb_otg_fs.c, links.c) and serves the update messages forever (lp_boot_poll), replies to the
 * link last used. BOOT and RESET come back here through a system reset (system.c), so this is
 * the only place that jumps. */
#include <stdint.h>

#include "lp_boot.h"
#include "lp_port.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"
#include "usb_otg_fs_regs.h"

typedef void (*vector)(void);

extern uint32_t __stack_top;

#define BOOT_VECTORS_ADDRESS 0x08000000u
#define RAM_START 0x20000000u
#define RAM_END 0x20020000u

/* Placed by boot.ld at lp_stm32_boot_signature_at, where the application looks (system.c). */
__attribute__((used, section(".boot_signature"))) static const lp_stm32_boot_signature boot_signature = {
    LP_STM32_BOOT_MAGIC, LP_BOOT_VERSION, ~LP_STM32_BOOT_MAGIC};

/* The CRC proves the image is the one that was sent, not that it was linked for the slot: a
 * stack pointer outside RAM or a reset vector outside the slot would fault at once, so such an
 * image stays unbooted and the board stays reachable in the bootloader. */
static bool application_vectors_plausible(void)
{
    const uint32_t sp = lp_stm32_app_vectors[0], pc = lp_stm32_app_vectors[1];
    const uint32_t slot = lp_port_slot_address();
    const uint32_t slot_end = slot + lp_image_slot_size();
    return sp > RAM_START && sp <= RAM_END && (sp & 7u) == 0 && (pc & 1u) != 0 && pc - 1u >= slot &&
           pc - 1u < slot_end;
}

/* Only the reset path calls this, before any peripheral was set up: the clock tree, GPIO, USART1,
 * TIM2 and the IWDG are as the reset left them. What could still be set is undone here: SysTick,
 * enabled or pending interrupts (e.g. left by a debugger that started the bootloader without a
 * reset). PRIMASK stays clear, as after a reset, because the application's start-up never clears
 * it; with every interrupt line disabled nothing can arrive before it sets up its own. */
__attribute__((noreturn)) static void jump_to_application(void)
{
    SYSTICK->CTRL = 0;
    for (unsigned i = 0; i < NVIC_WORDS; i++) {
        NVIC_ICER[i] = 0xFFFFFFFFu;
        NVIC_ICPR[i] = 0xFFFFFFFFu;
    }
    SCB->ICSR = SCB_ICSR_PENDSTCLR | SCB_ICSR_PENDSVCLR;
    const uint32_t sp = lp_stm32_app_vectors[0], pc = lp_stm32_app_vectors[1];
    SCB->VTOR = (uint32_t)lp_stm32_app_vectors;
    dsb_isb();
    /* From here the bootloader's stack is gone: nothing after the msr may touch it. */
    __asm__ volatile("msr msp, %0\n"
                     "bx %1\n"
                     :
                     : "r"(sp), "r"(pc)
                     : "memory");
    for (;;) {
    }
}

__attribute__((noreturn)) void lp_boot_reset_handler(void)
{
    SCB->VTOR = BOOT_VECTORS_ADDRESS; /* also when a debugger starts us through the 0x08000000 view */
    dsb_isb();
    lp_stm32_init_memory();
    /* The decision reads only flash (memory-mapped) and RAM: no clock, no timer, no watchdog, so
     * the application inherits a chip in its reset state. */
    lp_stm32_watchdog_hold(true);
    if (lp_boot_should_start_application() && application_vectors_plausible()) {
        jump_to_application();
    }
    lp_stm32_watchdog_hold(false);
    SCB_CPACR |= 0xFu << 20; /* the FPU, for the hard-float ABI the bootloader is built with */
    dsb_isb();
    lp_stm32_clock_init();
    lp_stm32_micros_init();
    lp_stm32_link_init();
    lp_boot_init(); /* writes the boot flush 0x00 (to USART1: no USB host has sent yet) */
    lp_stm32_usb_init(); /* CDC only, "latpanel bootloader"; off without the crystal and under QEMU */
    for (;;) {
        lp_boot_poll();
        if (lp_stm32_usb_attention) {
            lp_stm32_usb_poll(); /* the controller's events, in this one context (lp_usb_dcd.h) */
        }
    }
}

#define IRQ(n) (16 + (n))
#define VECTORS (16 + 82) /* STM32F405/407: 82 interrupts */

/* Only USART1 (QEMU's receive interrupt) and OTG_FS are used; everything else parks in the fault
 * handlers (runtime.c). */
__attribute__((used, section(".boot_vectors"))) static const vector boot_vectors[VECTORS] = {
    (vector)&__stack_top,
    lp_boot_reset_handler,
    [2] = lp_stm32_default_handler,          /* NMI */
    [3 ... 6] = lp_stm32_hard_fault_handler, /* HardFault, MemManage, BusFault, UsageFault */
    [7 ... IRQ(IRQ_USART1) - 1] = lp_stm32_default_handler,
    [IRQ(IRQ_USART1)] = lp_stm32_usart1_irq,
    [IRQ(IRQ_USART1) + 1 ... IRQ(IRQ_OTG_FS) - 1] = lp_stm32_default_handler,
    [IRQ(IRQ_OTG_FS)] = lp_stm32_otg_fs_irq, /* flags lp_stm32_usb_attention (usb_otg_fs.c) */
    [IRQ(IRQ_OTG_FS) + 1 ... VECTORS - 1] = lp_stm32_default_handler,
};
