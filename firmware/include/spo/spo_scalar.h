/* Scalar abstraction: one observer source over float32 or Q fixed point.
 * Placeholder contract; the firmware implementation fills in the
 * arithmetic. SPO_FIXED=1 selects the fixed-point build. */
#ifndef SPO_SPO_SCALAR_H
#define SPO_SPO_SCALAR_H
#include <stdint.h>
#if defined(SPO_FIXED) && SPO_FIXED
typedef int32_t spo_real_t; /* signal in Q(31-q_sig).q_sig */
typedef int32_t spo_coef_t; /* coefficient in Q(31-q_coef).q_coef */
#else
typedef float spo_real_t;
typedef float spo_coef_t;
#endif
#endif
