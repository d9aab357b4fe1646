/*
 * spo — scalar abstraction: one observer source over float32 or Q fixed point.
 *
 * SPO_FIXED=1 selects the fixed-point build; otherwise float32. The observer
 * (src/spo.c) is written once against the types and the spo_s_* operations
 * declared here; the operations themselves live in src/spo_arith.h (private).
 *
 * Fixed-point formats (all scaling chosen at run time by the configuration):
 *   spo_real_t  signals and states, signed Q(31-q_sig).q_sig in an int32
 *   spo_coef_t  coefficients,       signed Q(31-q_coef).q_coef in an int32
 *   spo_acc_t   accumulator of coefficient x signal products, int64 in
 *               Q(63-q_sig-q_coef).(q_sig+q_coef); additions saturate.
 * See docs/firmware.md ("Numeric backends") for rounding and saturation.
 */
#ifndef SPO_SPO_SCALAR_H
#define SPO_SPO_SCALAR_H

#include <stdint.h>

#if defined(SPO_FIXED) && SPO_FIXED

typedef int32_t spo_real_t; /* signal in Q(31-q_sig).q_sig */
typedef int32_t spo_coef_t; /* coefficient in Q(31-q_coef).q_coef */
typedef int64_t spo_acc_t;  /* products, Q(q_sig+q_coef), saturating */

/* Default formats for hand-written or generated configurations; the
 * runtime uses cfg->q_sig / cfg->q_coef, these only feed the literal
 * macros below. Override with -D to match a configuration. */
#ifndef SPO_Q_SIG
#define SPO_Q_SIG 20
#endif
#ifndef SPO_Q_COEF
#define SPO_Q_COEF 22
#endif

/* Round-half-away-from-zero conversion of a real constant to Q(q). Meant
 * for static initialisers (an integer constant expression once folded:
 * no floating point survives into the object code). The value must be
 * representable; the compiler does not saturate it. */
#define SPO_FIX(x, q) \
    ((int32_t)((x) * (double)(1LL << (q)) + (((x) >= 0) ? 0.5 : -0.5)))
#define SPO_REAL(x) SPO_FIX((x), SPO_Q_SIG)
#define SPO_COEF(x) SPO_FIX((x), SPO_Q_COEF)

#else /* float32 */

typedef float spo_real_t;
typedef float spo_coef_t;
typedef float spo_acc_t;

#ifndef SPO_Q_SIG
#define SPO_Q_SIG 20 /* unused by the float build; keeps configs portable */
#endif
#ifndef SPO_Q_COEF
#define SPO_Q_COEF 22
#endif
#define SPO_REAL(x) ((float)(x))
#define SPO_COEF(x) ((float)(x))

#endif /* SPO_FIXED */

#endif /* SPO_SPO_SCALAR_H */
