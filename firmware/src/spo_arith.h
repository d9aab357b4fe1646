/*
 * spo — private scalar operations behind spo_scalar.h.
 *
 * The observer calls only these operations, so one source serves both
 * numeric builds. Every fixed-point routine states its scaling, rounding
 * and saturation; a saturation increments num->sat, which the caller folds
 * into the diagnostics counter (no hidden state: the context lives on the
 * caller's stack).
 *
 * The operations of each backend are in their own header, included here:
 * spo_arith_q.h (SPO_FIXED=1) and spo_arith_f32.h (float32). Both define the
 * same names with the same contracts.
 */
#ifndef SPO_SRC_SPO_ARITH_H
#define SPO_SRC_SPO_ARITH_H

#include <stdint.h>
#include <string.h>

#include "spo/spo_scalar.h"

/* Per-call numeric context (on the caller's stack). */
typedef struct {
    uint8_t q_sig;  /* fractional bits of reals (fixed build) */
    uint8_t q_coef; /* fractional bits of coefficients (fixed build) */
    uint32_t sat;   /* saturations during this call */
} spo_num_t;

static inline void spo_num_sat(spo_num_t *num)
{
    if (num->sat != UINT32_MAX) {
        num->sat++;
    }
}

#if defined(SPO_FIXED) && SPO_FIXED
#include "spo_arith_q.h"
#else
#include "spo_arith_f32.h"
#endif

#endif /* SPO_SRC_SPO_ARITH_H */
