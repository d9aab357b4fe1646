/*
 * spo — access to the fields shared by the receive (ISR) and main contexts.
 *
 * Two implementations with the same guarantees for the single-producer /
 * single-consumer ring and the receive-side counters:
 *
 *  - C11 (SPO_USE_C11_ATOMICS=1): <stdatomic.h>, acquire loads and release
 *    stores of 32-bit indices and counters.
 *  - Port hook (SPO_USE_C11_ATOMICS=0, the path taken under -std=c99):
 *    volatile fields with SPO_PORT_BARRIER() between the payload and the
 *    index that publishes it, and as the fences of the counter snapshot. The
 *    application must then guarantee (see docs/firmware.md) that
 *    SPO_PORT_BARRIER() orders all memory accesses before it against all
 *    after it, for the compiler and, on a multi-core or weakly ordered
 *    target, for the hardware. The default on GCC/Clang is
 *    __sync_synchronize() (a compiler barrier plus DMB on Arm, MFENCE on
 *    x86), valid everywhere; a single-core Cortex-M port may define it as a
 *    compiler-only barrier. No access width is assumed atomic beyond a byte:
 *    the ring indices are bytes, and torn reads of the 32-bit receive
 *    counters are caught by the version re-check in spo.c.
 */
#ifndef SPO_SRC_SPO_PORT_H
#define SPO_SRC_SPO_PORT_H

#include "spo/spo.h"

#if SPO_USE_C11_ATOMICS

#define SPO_LOAD_ACQ(p) atomic_load_explicit((p), memory_order_acquire)
#define SPO_LOAD_ACQ8(p) atomic_load_explicit((p), memory_order_acquire)
#define SPO_LOAD_RLX(p) atomic_load_explicit((p), memory_order_relaxed)
#define SPO_STORE_REL(p, v) atomic_store_explicit((p), (v), memory_order_release)
#define SPO_STORE_REL8(p, v) atomic_store_explicit((p), (v), memory_order_release)
#define SPO_STORE_RLX(p, v) atomic_store_explicit((p), (v), memory_order_relaxed)
#define SPO_SHARED_INIT(p, v) atomic_init((p), (v))
#define SPO_FENCE_ACQ() atomic_thread_fence(memory_order_acquire)
#define SPO_FENCE_REL() atomic_thread_fence(memory_order_release)

#else

#ifndef SPO_PORT_BARRIER
#if defined(__GNUC__) || defined(__clang__)
#define SPO_PORT_BARRIER() __sync_synchronize()
#else
#error "spo: no C11 atomics; define SPO_PORT_BARRIER() for this compiler (docs/firmware.md)"
#endif
#endif

/* Test instrumentation: called before every access to a shared field, so a
 * test can run a simulated interrupt between any two of them
 * (tests/firmware/test_isr.c). Empty unless defined. */
#ifndef SPO_PORT_ACCESS_HOOK
#define SPO_PORT_ACCESS_HOOK() ((void)0)
#endif

static inline uint32_t spo_port_load_acq(const spo_shared_u32_t *p)
{
    uint32_t v;
    SPO_PORT_ACCESS_HOOK();
    v = *p;
    SPO_PORT_BARRIER(); /* later accesses may not move before this load */
    return v;
}

static inline uint8_t spo_port_load_acq8(const spo_shared_u8_t *p)
{
    uint8_t v;
    SPO_PORT_ACCESS_HOOK();
    v = *p;
    SPO_PORT_BARRIER();
    return v;
}

static inline void spo_port_store_rel(spo_shared_u32_t *p, uint32_t v)
{
    SPO_PORT_BARRIER(); /* earlier accesses complete before publication */
    SPO_PORT_ACCESS_HOOK();
    *p = v;
}

static inline void spo_port_store_rel8(spo_shared_u8_t *p, uint8_t v)
{
    SPO_PORT_BARRIER();
    SPO_PORT_ACCESS_HOOK();
    *p = v;
}

/* SPO_PORT_BARRIER() may be a statement (an asm block), so the fences are
 * used only as statements. */
static inline void spo_port_fence(void) { SPO_PORT_BARRIER(); }

#define SPO_LOAD_ACQ(p) spo_port_load_acq(p)
#define SPO_LOAD_ACQ8(p) spo_port_load_acq8(p)
#define SPO_LOAD_RLX(p) (SPO_PORT_ACCESS_HOOK(), *(p))
#define SPO_STORE_REL(p, v) spo_port_store_rel((p), (v))
#define SPO_STORE_REL8(p, v) spo_port_store_rel8((p), (v))
#define SPO_STORE_RLX(p, v) (SPO_PORT_ACCESS_HOOK(), (void)(*(p) = (v)))
#define SPO_SHARED_INIT(p, v) (*(p) = (v))
/* A full barrier is both an acquire and a release fence. */
#define SPO_FENCE_ACQ() spo_port_fence()
#define SPO_FENCE_REL() spo_port_fence()

#endif

#endif /* SPO_SRC_SPO_PORT_H */
