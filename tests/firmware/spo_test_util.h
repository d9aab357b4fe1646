/* Helpers shared by the firmware tests: conversions between double and the
 * build's scalar type, and assertions on doubles with a readable message. */
#ifndef SPO_TEST_UTIL_H
#define SPO_TEST_UTIL_H

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "spo/spo.h"

#if defined(SPO_FIXED) && SPO_FIXED
#define SPO_TEST_FIXED 1
#else
#define SPO_TEST_FIXED 0
#endif

/* double -> scalar with the formats of the test configurations
 * (SPO_Q_SIG fractional bits in the fixed build). */
static inline spo_real_t to_real(double v)
{
#if SPO_TEST_FIXED
    return (spo_real_t)llround(v * (double)(1LL << SPO_Q_SIG));
#else
    return (spo_real_t)v;
#endif
}

static inline double from_real(spo_real_t v)
{
#if SPO_TEST_FIXED
    return (double)v / (double)(1LL << SPO_Q_SIG);
#else
    return (double)v;
#endif
}

/* Smallest step of a signal in this build (fixed: one LSB of Q(q_sig)). */
static inline double real_lsb(void)
{
#if SPO_TEST_FIXED
    return 1.0 / (double)(1LL << SPO_Q_SIG);
#else
    return 0.0;
#endif
}

#define ASSERT_NEAR(actual, expected, tol)                                                      \
    do {                                                                                        \
        const double a_ = (double)(actual), e_ = (double)(expected), t_ = (double)(tol);        \
        if (!(fabs(a_ - e_) <= t_)) {                                                           \
            print_error("%s = %.9g, expected %s = %.9g within %.3g (diff %.3g)\n", #actual, a_, \
                        #expected, e_, t_, fabs(a_ - e_));                                      \
            fail();                                                                             \
        }                                                                                       \
    } while (0)

#endif
