#include "lp_test.h"

int lp_test_failures;

int lp_test_main(int argc, char **argv, const lp_suite *suites, size_t count)
{
    int ran = 0;
    for (size_t i = 0; i < count; i++) {
        int wanted = argc < 2;
        for (int a = 1; a < argc; a++) {
            wanted |= strcmp(argv[a], suites[i].name) == 0;
        }
        if (wanted) {
            int before = lp_test_failures;
            suites[i].run();
            printf("%-28s %s\n", suites[i].name, lp_test_failures == before ? "ok" : "FAILED");
            ran++;
        }
    }
    if (ran == 0 || ran < argc - 1) {
        fprintf(stderr, "unknown suite name among the arguments\n");
        return 2;
    }
    if (lp_test_failures) {
        fprintf(stderr, "%d check(s) failed\n", lp_test_failures);
        return 1;
    }
    return 0;
}
