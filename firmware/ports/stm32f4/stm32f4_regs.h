/* The few STM32F405/407 registers this port touches, from RM0090 (no vendor headers or HAL).
 * Register blocks as structs of volatile words, bit positions as plain constants. */
#ifndef STM32F4_REGS_H
#define STM32F4_REGS_H

#include <stdint.h>

#define REG volatile uint32_t

typedef struct {
    REG CR, PLLCFGR, CFGR, CIR, AHB1RSTR, AHB2RSTR, AHB3RSTR, RES0, APB1RSTR, APB2RSTR, RES1[2];
    REG AHB1ENR, AHB2ENR, AHB3ENR, RES2, APB1ENR, APB2ENR, RES3[2];
    REG AHB1LPENR, AHB2LPENR, AHB3LPENR, RES4, APB1LPENR, APB2LPENR, RES5[2];
    REG BDCR, CSR;
} rcc_regs;
#define RCC ((rcc_regs *)0x40023800u)
#define RCC_CR_HSION (1u << 0)
#define RCC_CR_HSIRDY (1u << 1)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CFGR_SW_MASK 3u
#define RCC_CFGR_SW_HSI 0u
#define RCC_CFGR_SW_PLL 2u
#define RCC_CFGR_SWS_SHIFT 2
#define RCC_CFGR_PPRE1_DIV4 (5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (4u << 13)
#define RCC_AHB1ENR_GPIOA (1u << 0)
#define RCC_AHB1ENR_GPIOB (1u << 1)
#define RCC_AHB1ENR_GPIOC (1u << 2)
#define RCC_AHB1ENR_DMA2 (1u << 22)
#define RCC_APB1ENR_TIM2 (1u << 0)
#define RCC_APB1ENR_TIM3 (1u << 1)
#define RCC_APB1ENR_PWR (1u << 28)
#define RCC_APB2ENR_USART1 (1u << 4)
#define RCC_APB2ENR_SPI1 (1u << 12)
/* values out of reset (RM0090 7.3): what the bootloader leaves behind for the application */
#define RCC_PLLCFGR_RESET 0x24003010u

typedef struct {
    REG CR, CSR;
} pwr_regs;
#define PWR ((pwr_regs *)0x40007000u)
#define PWR_CR_VOS (1u << 14)

typedef struct {
    REG ACR, KEYR, OPTKEYR, SR, CR, OPTCR;
} flash_regs;
#define FLASH_IF ((flash_regs *)0x40023C00u)
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)
#define FLASH_ACR_ICRST (1u << 11)
#define FLASH_ACR_DCRST (1u << 12)
#define FLASH_SR_EOP (1u << 0)
#define FLASH_SR_ERRORS (0xF2u) /* OPERR, WRPERR, PGAERR, PGPERR, PGSERR */
#define FLASH_SR_BSY (1u << 16)
#define FLASH_CR_PG (1u << 0)
#define FLASH_CR_SER (1u << 1)
#define FLASH_CR_SNB_SHIFT 3
#define FLASH_CR_PSIZE_X8 (0u << 8)
#define FLASH_CR_PSIZE_X32 (2u << 8)
#define FLASH_CR_STRT (1u << 16)
#define FLASH_CR_LOCK (1u << 31)
#define FLASH_KEY1 0x45670123u
#define FLASH_KEY2 0xCDEF89ABu

typedef struct {
    REG MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2];
} gpio_regs;
#define GPIOA ((gpio_regs *)0x40020000u)
#define GPIOB ((gpio_regs *)0x40020400u)
#define GPIOC ((gpio_regs *)0x40020800u)

typedef struct {
    REG SR, DR, BRR, CR1, CR2, CR3, GTPR;
} usart_regs;
#define USART1 ((usart_regs *)0x40011000u)
#define USART_SR_FE (1u << 1)
#define USART_SR_NF (1u << 2)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TC (1u << 6)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_OVER8 (1u << 15)
#define USART_CR3_DMAR (1u << 6)

typedef struct {
    REG CR1, CR2, SR, DR, CRCPR, RXCRCR, TXCRCR, I2SCFGR, I2SPR;
} spi_regs;
#define SPI1 ((spi_regs *)0x40013000u)
#define SPI_CR1_MSTR (1u << 2)
#define SPI_CR1_BR_SHIFT 3
#define SPI_CR1_SPE (1u << 6)
#define SPI_CR1_LSBFIRST (1u << 7)
#define SPI_CR1_SSI (1u << 8)
#define SPI_CR1_SSM (1u << 9)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)
#define SPI_CR2_TXDMAEN (1u << 1)

/* DMA2 (RM0090 10.5): four interrupt flag words, then eight streams of six registers. */
typedef struct {
    REG CR, NDTR, PAR, M0AR, M1AR, FCR;
} dma_stream_regs;
typedef struct {
    REG LISR, HISR, LIFCR, HIFCR;
    dma_stream_regs S[8];
} dma_regs;
#define DMA2 ((dma_regs *)0x40026400u)
#define DMA_SxCR_EN (1u << 0)
#define DMA_SxCR_DIR_M2P (1u << 6)
#define DMA_SxCR_CIRC (1u << 8)
#define DMA_SxCR_MINC (1u << 10)
#define DMA_SxCR_PL_HIGH (2u << 16)
#define DMA_SxCR_CHSEL_SHIFT 25
/* LIFCR: stream 3's flags from bit 22 (FEIF 22, DMEIF 24, TEIF 25, HTIF 26, TCIF 27) */
#define DMA_LIFCR_ALL3 (0x3Du << 22)
/* LIFCR: stream 2's from bit 16 (FEIF 16, DMEIF 18, TEIF 19, HTIF 20, TCIF 21) */
#define DMA_LIFCR_ALL2 (0x3Du << 16)

typedef struct {
    REG CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR, CCR1, CCR2, CCR3, CCR4;
} tim_regs;
#define TIM2 ((tim_regs *)0x40000000u)
#define TIM3 ((tim_regs *)0x40000400u)
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_URS (1u << 2)
#define TIM_CR1_OPM (1u << 3)
#define TIM_DIER_UIE (1u << 0)
#define TIM_SR_UIF (1u << 0)
#define TIM_EGR_UG (1u << 0)

typedef struct {
    REG KR, PR, RLR, SR;
} iwdg_regs;
#define IWDG ((iwdg_regs *)0x40003000u)

typedef struct {
    REG CPUID, ICSR, VTOR, AIRCR, SCR, CCR;
} scb_regs;
#define SCB_ICSR_PENDSTCLR (1u << 25)
#define SCB_ICSR_PENDSVCLR (1u << 27)
#define SCB ((scb_regs *)0xE000ED00u)
#define SCB_CPACR (*(REG *)0xE000ED88u)
#define SCB_AIRCR_RESET (0x05FA0000u | (1u << 2)) /* VECTKEY | SYSRESETREQ */

typedef struct {
    REG CTRL, LOAD, VAL, CALIB;
} systick_regs;
#define SYSTICK ((systick_regs *)0xE000E010u)

#define SHPR3_SYSTICK (*(volatile uint8_t *)0xE000ED23u) /* SysTick priority */

#define NVIC_ISER ((REG *)0xE000E100u)
#define NVIC_ICER ((REG *)0xE000E180u)
#define NVIC_WORDS 8u /* ISER/ICER/ICPR words: 240 lines, more than the 82 the F405/407 has */
#define NVIC_ICPR ((REG *)0xE000E280u)
#define NVIC_IPR ((volatile uint8_t *)0xE000E400u)

/* interrupt numbers (RM0090 table 61) */
#define IRQ_TIM2 28
#define IRQ_TIM3 29
#define IRQ_USART1 37

static inline void nvic_enable(unsigned irq, uint8_t priority)
{
    NVIC_IPR[irq] = priority;
    NVIC_ICPR[irq >> 5] = 1u << (irq & 31u);
    NVIC_ISER[irq >> 5] = 1u << (irq & 31u);
}

/* A pin's mode (MODER: 1 output, 2 alternate function) and, for mode 2, its function number. */
#define GPIO_OUT 1u
#define GPIO_AF 2u
static inline void gpio_mode(gpio_regs *port, unsigned pin, unsigned mode, unsigned af)
{
    port->MODER = (port->MODER & ~(3u << (2 * pin))) | (mode << (2 * pin));
    port->OSPEEDR |= 3u << (2 * pin); /* very high speed: clean edges on the chain */
    if (mode == GPIO_AF) {
        volatile uint32_t *afr = &port->AFR[pin >> 3];
        *afr = (*afr & ~(0xFu << (4 * (pin & 7u)))) | (af << (4 * (pin & 7u)));
    }
}

static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n cpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" ::"r"(primask) : "memory");
}

static inline void dsb_isb(void)
{
    __asm__ volatile("dsb\n isb" ::: "memory");
}

#endif /* STM32F4_REGS_H */
