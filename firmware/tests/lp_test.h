/* A minimal test harness: CHECK counts failures and reports where; a test program runs the
 * suites named on its command line (one ctest test per suite) and exits 1 on any failure. */
#ifndef LP_TEST_H
#define LP_TEST_H

#include <stdint.h>
#include <stdio.h>
#include <string.h>

extern int lp_test_failures;

#define CHECK(cond)                                                                              \
    do {                                                                                         \
        if (!(cond)) {                                                                           \
            lp_test_failures++;                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);            \
        }                                                                                        \
    } while (0)

#define CHECKF(cond, ...)                                                                        \
    do {                                                                                         \
        if (!(cond)) {                                                                           \
            lp_test_failures++;                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond);            \
            fprintf(stderr, __VA_ARGS__);                                                        \
            fputc('\n', stderr);                                                                 \
        }                                                                                        \
    } while (0)

typedef struct {
    const char *name;
    void (*run)(void);
} lp_suite;

/* xorshift32: deterministic pseudo-random numbers, so a failure reproduces. */
static inline uint32_t lp_test_xorshift32(uint32_t *state)
{
    uint32_t x = *state;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    return *state = x;
}

/* Runs the suites named in argv (all of them without arguments). */
int lp_test_main(int argc, char **argv, const lp_suite *suites, size_t count);

#endif
