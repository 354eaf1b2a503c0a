/* GPIO ports A, B, C: the state of one port (native_gpio.c). */
#ifndef LP_NATIVE_GPIO_H
#define LP_NATIVE_GPIO_H

#include <stdint.h>

typedef struct {
    uint32_t moder, otyper, ospeedr, pupdr, odr, afr[2];
    uint32_t locked;      /* pins whose configuration LCKR froze */
    uint32_t lock_active, lckr, lock_step;
    int8_t level[16];     /* the level last traced per pin, -1: never traced (kept while undriven) */
    int8_t external[16];  /* the level applied from outside the chip, -1: none */
    int8_t driver_af[16]; /* the alternate function a timer channel drives the pin in, -1: none */
    int8_t driver_tim[16], driver_channel[16]; /* which timer (0 TIM2, 1 TIM3) and channel 1..4 */
} lp_gpio;

#endif
