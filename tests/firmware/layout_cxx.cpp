// The C++ view of spo.h (as the harness includes it): reports the layout of
// spo_observer_t so test_spo can compare it with the C library's view. The
// shared fields are volatile here and _Atomic in a C11 build.
#include <cstddef>

#include "spo/spo.h"

extern "C" std::size_t spo_cxx_layout(std::size_t *offsets, std::size_t n);

extern "C" std::size_t spo_cxx_layout(std::size_t *offsets, std::size_t n)
{
    const std::size_t all[] = {
        offsetof(spo_observer_t, cfg),  offsetof(spo_observer_t, w),
        offsetof(spo_observer_t, c),    offsetof(spo_observer_t, age_us),
        offsetof(spo_observer_t, main), offsetof(spo_observer_t, rx),
        offsetof(spo_observer_t, head), offsetof(spo_observer_t, tail),
        offsetof(spo_observer_t, ring),
    };
    for (std::size_t i = 0; i < n && i < sizeof all / sizeof all[0]; i++) {
        offsets[i] = all[i];
    }
    return sizeof(spo_observer_t);
}
