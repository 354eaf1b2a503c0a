/* lp_port_micros: TIM2 (32 bit) counting at 1 MHz, wrapping at 2^32 as lp_port.h asks. Shared by
 * both programs (link and flash timeouts, the protocol's uptime). */
#include "lp_port.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"

void lp_stm32_micros_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_TIM2;
    (void)RCC->APB1ENR;
    TIM2->CR1 = TIM_CR1_URS;
    TIM2->PSC = lp_stm32_clock.timclk_hz / 1000000u - 1u;
    TIM2->ARR = 0xFFFFFFFFu;
    TIM2->EGR = TIM_EGR_UG;
    TIM2->CNT = 0;
    TIM2->CR1 = TIM_CR1_URS | TIM_CR1_CEN;
}

uint32_t lp_port_micros(void)
{
    return TIM2->CNT;
}
