/*
 * Processor-in-the-loop application of the spo observer on the MPS2 images
 * (docs/firmware.md, "On a Cortex-M (QEMU)"): the unchanged library object
 * and a generated design configuration, driven over UART0 by a host.
 *
 *   - time: CMSDK timer 0 counts down at SYSCLK (25 MHz) with a period of
 *     exactly 100 ms; its interrupt adds 100 000 us to a 32-bit base, which
 *     wraps with the library's time. tgt_now_us() = base + elapsed ticks / 25.
 *   - receive: the UART0 RX interrupt assembles frames; a DATA frame becomes
 *     spo_receive from the ISR, stamped with the time at frame completion.
 *     An ADVANCE frame asks the main loop for one spo_advance, and reception
 *     goes on, so packets arrive while it runs, as on a board. A HOLD frame
 *     pauses reception until its instant, which timer 1 ends from its
 *     interrupt, whatever the main loop is doing. Any other command goes to
 *     the main loop, and reception pauses until it is done. A pause disables
 *     the RX interrupt in the NVIC: the next byte stays in the UART, and QEMU
 *     takes no further byte from the host. That keeps the host's script in
 *     order and places each packet at its instant.
 *   - main loop: spo_advance every period (SysTick) or on an ADVANCE frame,
 *     estimates and diagnostics back as frames, the call log when enabled.
 *
 * How the main loop waits, under `-icount shift=N,sleep=off`: virtual time
 * advances by 2^N ns per instruction, and while the core sleeps it jumps to
 * the next timer deadline. So while a HOLD is pending the main loop busy-
 * waits (nothing can arrive; the hold, the step period and the clock then
 * end exactly at their instants), and while it waits for bytes it sleeps
 * (WFI) for 1 us at a time, on the dual timer: each sleep lets QEMU's main
 * loop hand the UART its next byte, and costs 1 us of virtual time however
 * long the host takes. It never sleeps until a deadline that matters: QEMU
 * 7.2 adds such a jump twice when the sleep ends at the timer it waits for
 * (a WFI toward a timer d us away woke 2d later, measured), while a 1 us
 * nap overshoots by at most 1 us. A busy loop waiting for bytes would let
 * virtual time run on at the instruction rate for as long as the host takes.
 */
#include <stdint.h>
#include <string.h>

#include "spo/spo.h"
#include "spo_design.h"
#include "tgt_mps2.h"
#include "tgt_proto.h"
#include "tgt_startup.h"

#define TGT_CLOCK_PERIOD_US 100000u
#define TGT_CLOCK_RELOAD (TGT_CLOCK_PERIOD_US * TGT_TICKS_PER_US - 1u)
/* The time starts 1 s before the 32-bit wrap, so every run crosses it. */
#ifndef TGT_CLOCK_START_US
#define TGT_CLOCK_START_US 0xFFF0BDC0u /* 2^32 - 10^6 */
#endif
#ifndef TGT_PERIOD_US
#define TGT_PERIOD_US 10000u /* the step period until a MODE command sets another */
#endif
#define TGT_NAP_TICKS TGT_TICKS_PER_US /* the idle loop's sleep: 1 us */
#define TGT_HOLD_MAX_US 100000000u     /* one timer 1 shot: 2.5e9 ticks < 2^32 */

/* Interrupt priorities in the top two bits, the only ones ARMv6-M has. The
 * clock's overflow is highest (its handler must not wait behind a frame);
 * the receive ISR preempts the main loop's spo_advance, as it would on a
 * board; the hold's end, SysTick and the nap follow. */
#define TGT_PRIO_TIMER0 0x00u
#define TGT_PRIO_UART_RX 0x40u
#define TGT_PRIO_WAKE 0x80u

static spo_observer_t tgt_obs;

static volatile uint32_t tgt_clock_base; /* us at the last period boundary of timer 0 */
static volatile uint32_t tgt_ticks;      /* SysTick interrupts so far */
static uint32_t tgt_ticks_seen;          /* main: the ticks already served */
static volatile uint32_t tgt_mode;       /* TGT_MODE_*; the receive ISR reads LOG */
static uint32_t tgt_period_us;
static uint32_t tgt_t0_us;
static spo_status_t tgt_init_status;

/* One command from the receive ISR to the main loop. Reception pauses while
 * it is pending, so one slot is enough. ADVANCE requests are counted
 * instead: the main loop serves them before the slot, in the order the
 * host sent them (an ADVANCE frame always precedes a later command). */
static volatile uint32_t tgt_cmd_pending;
static volatile uint32_t tgt_adv_requested; /* written by the receive ISR */
static uint32_t tgt_adv_served;
static volatile uint32_t tgt_rx_paused;
static volatile uint32_t tgt_hold_active; /* a HOLD pauses reception until tgt_hold_until */
static uint32_t tgt_hold_until;
static uint8_t tgt_cmd_type;
static uint8_t tgt_cmd_count;
static uint32_t tgt_cmd_words[2];

/* Receive counters, written by the receive ISR only. */
static volatile uint32_t tgt_rx_frames;
static volatile uint32_t tgt_rx_crc_errors;
static volatile uint32_t tgt_rx_bad;
static volatile uint32_t tgt_rx_overruns;

void SysTick_Handler(void);
void TIMER0_Handler(void);
void TIMER1_Handler(void);
void DUALTIMER_Handler(void);
void UART0RX_Handler(void);

static uint32_t tgt_irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}

static void tgt_irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" ::"r"(primask) : "memory");
}

static void tgt_set_priority(uint32_t irq, uint32_t prio)
{
    const uint32_t shift = 8u * (irq % 4u);
    TGT_NVIC_IPR(irq) = (TGT_NVIC_IPR(irq) & ~(0xFFu << shift)) | (prio << shift);
}

/* ---- the microsecond clock (timer 0) ---------------------------------- */

/* The period boundary is the instant VALUE reaches 0, where the interrupt
 * is raised; VALUE = v > 0 is R + 1 - v ticks after it (R = RELOAD). */
static void tgt_clock_start(void)
{
    tgt_clock_base = TGT_CLOCK_START_US;
    TGT_TIMER_CTRL(TGT_TIMER0_BASE) = 0u;
    TGT_TIMER_RELOAD(TGT_TIMER0_BASE) = TGT_CLOCK_RELOAD;
    TGT_TIMER_INTSTATUS(TGT_TIMER0_BASE) = 1u;
    TGT_TIMER_CTRL(TGT_TIMER0_BASE) = TGT_TIMER_CTRL_EN | TGT_TIMER_CTRL_IRQEN;
}

void TIMER0_Handler(void)
{
    TGT_TIMER_INTSTATUS(TGT_TIMER0_BASE) = 1u;
    tgt_clock_base = tgt_clock_base + TGT_CLOCK_PERIOD_US;
}

/* Any context. With interrupts masked the base cannot move; a boundary that
 * passed but is not yet counted shows as the pending interrupt, and then
 * VALUE is read again after it, so the result never goes backwards. */
static uint32_t tgt_now_us(void)
{
    const uint32_t primask = tgt_irq_save();
    uint32_t v = TGT_TIMER_VALUE(TGT_TIMER0_BASE);
    uint32_t base = tgt_clock_base;
    uint32_t elapsed;
    if ((TGT_TIMER_INTSTATUS(TGT_TIMER0_BASE) & 1u) != 0u) {
        v = TGT_TIMER_VALUE(TGT_TIMER0_BASE);
        base += TGT_CLOCK_PERIOD_US;
    }
    tgt_irq_restore(primask);
    elapsed = v == 0u ? 0u : TGT_CLOCK_RELOAD + 1u - v;
    return base + elapsed / TGT_TICKS_PER_US;
}

/* ---- the idle nap (dual timer) and the step period (SysTick) --------- */

static void tgt_nap_arm(uint32_t ticks)
{
    const uint32_t ctrl = TGT_DUAL_CTRL_ONESHOT | TGT_DUAL_CTRL_SIZE32 | TGT_DUAL_CTRL_INTEN |
                          TGT_DUAL_CTRL_PERIODIC;
    TGT_DUAL1_CONTROL = ctrl;
    TGT_DUAL1_INTCLR = 1u;
    TGT_DUAL1_LOAD = ticks;
    TGT_DUAL1_CONTROL = ctrl | TGT_DUAL_CTRL_ENABLE;
}

/* It only wakes the core. */
void DUALTIMER_Handler(void) { TGT_DUAL1_INTCLR = 1u; }

void SysTick_Handler(void) { tgt_ticks = tgt_ticks + 1u; }

static void tgt_set_mode(uint32_t flags, uint32_t period_us)
{
    TGT_SYST_CSR = 0u;
    flags &= TGT_MODE_PERIOD | TGT_MODE_LOG | TGT_MODE_EST;
    if ((flags & TGT_MODE_PERIOD) != 0u) {
        if (period_us == 0u || period_us > (0x1000000u / TGT_TICKS_PER_US)) {
            flags &= ~TGT_MODE_PERIOD; /* SysTick counts 24 bits */
        } else {
            tgt_period_us = period_us;
            TGT_SYST_RVR = period_us * TGT_TICKS_PER_US - 1u;
            TGT_SYST_CVR = 0u;
            TGT_SYST_CSR = TGT_SYST_CSR_CLKSOURCE | TGT_SYST_CSR_TICKINT | TGT_SYST_CSR_ENABLE;
        }
    }
    tgt_ticks_seen = tgt_ticks;
    tgt_mode = flags;
}

/* ---- frames from the main context ------------------------------------- */

/* The receive ISR also queues frames; masking it keeps one producer. */
static void tgt_put(uint8_t type, uint8_t node, const uint32_t *words, uint32_t count)
{
    const uint32_t primask = tgt_irq_save();
    (void)tgt_frame_put(type, node, words, count);
    tgt_irq_restore(primask);
}

static uint32_t tgt_hex32(const char *s)
{
    uint32_t v = 0u;
    uint32_t k;
    for (k = 0; k < 8u && s[k] != '\0'; k++) {
        const char c = s[k];
        const uint32_t d = (c >= '0' && c <= '9')   ? (uint32_t)(c - '0')
                           : (c >= 'a' && c <= 'f') ? (uint32_t)(c - 'a') + 10u
                                                    : 0u;
        v = (v << 4) | d;
    }
    return v;
}

static void tgt_send_info(void)
{
    uint32_t w[16];
    w[0] = TGT_PROTO_VERSION;
    w[1] = TGT_SCB_CPUID;
    w[2] = TGT_SCC_ID;
#if defined(SPO_FIXED) && SPO_FIXED
    w[3] = 1u;
#else
    w[3] = 0u;
#endif
    w[4] = spo_design.q_sig;
    w[5] = (uint32_t)spo_design.n_x | ((uint32_t)spo_design.n_z << 8) |
           ((uint32_t)spo_design.n_nodes << 16);
    w[6] = tgt_t0_us;
    w[7] = (uint32_t)tgt_init_status;
    w[8] = (uint32_t)sizeof(spo_observer_t);
    w[9] = tgt_stack_size();
    w[10] = tgt_mode;
    w[11] = tgt_period_us;
    w[12] = TGT_CLOCK_START_US;
    w[13] = tgt_hex32(SPO_DESIGN_JSON_SHA256); /* the design the image was built with */
    w[14] = spo_design.max_step_us;
#if defined(__ARM_FP)
    /* rounding and flush-to-zero mode of the float build, which the replay's
     * bit-for-bit comparison assumes IEEE (round to nearest, subnormals) */
    __asm__ volatile("vmrs %0, fpscr" : "=r"(w[15]));
#else
    w[15] = 0u;
#endif
    tgt_put(TGT_F_INFO, 0u, w, 16u);
}

static void tgt_send_diag(void)
{
    spo_diag_t d;
    uint32_t w[22];
    const spo_status_t st = spo_get_diag(&tgt_obs, &d);
    w[0] = d.t_us;
    w[1] = d.accepted;
    w[2] = d.rejected_node;
    w[3] = d.rejected_length;
    w[4] = d.rejected_nonfinite;
    w[5] = d.rejected_stale;
    w[6] = d.queue_overflows;
    w[7] = d.saturations;
    w[8] = d.mati_exceeded_mask;
    w[9] = (uint32_t)d.last_error;
    w[10] = d.rejected_range;
    w[11] = d.divergences;
    w[12] = d.diverged;
    w[13] = d.mati_channel_mask;
    w[14] = (uint32_t)st;
    w[15] = tgt_stack_size();
    w[16] = tgt_stack_unused();
    w[17] = tgt_tx_drops();
    w[18] = tgt_rx_frames;
    w[19] = tgt_rx_crc_errors;
    w[20] = tgt_rx_bad;
    w[21] = tgt_rx_overruns;
    tgt_put(TGT_F_DIAG_REPLY, 0u, w, 22u);
}

/* ---- observer calls of the main context ------------------------------- */

/* With the receive interrupt disabled (at boot, or as a command, which
 * pauses reception): spo_init is not ISR-safe. */
static void tgt_observer_init(void)
{
    uint32_t w[2];
    tgt_t0_us = tgt_now_us();
    tgt_init_status = spo_init(&tgt_obs, &spo_design, tgt_t0_us);
    if ((tgt_mode & TGT_MODE_LOG) != 0u) {
        w[0] = tgt_t0_us;
        w[1] = (uint32_t)tgt_init_status;
        tgt_put(TGT_F_LOG_INIT, 0u, w, 2u);
    }
    tgt_send_info();
}

static void tgt_advance(int send_estimate)
{
    spo_real_t x[SPO_MAX_NX];
    spo_real_t z[SPO_MAX_NZ];
    uint32_t w[2u + SPO_MAX_NX + SPO_MAX_NZ];
    uint32_t primask;
    uint32_t t;
    uint32_t k;
    uint32_t n = 2u;
    spo_status_t st;

    /* The time and its log entry together, with the receive ISR masked: a
     * packet logged before this entry was queued before spo_advance started,
     * one logged after it is stamped at t or later. */
    primask = tgt_irq_save();
    t = tgt_now_us();
    if ((tgt_mode & TGT_MODE_LOG) != 0u) {
        (void)tgt_frame_put(TGT_F_LOG_ADVANCE, 0u, &t, 1u);
    }
    tgt_irq_restore(primask);

    st = spo_advance(&tgt_obs, t);
    if (st == SPO_ERR_DIVERGED) {
        /* restart from the configured initial estimate, as the example does */
        w[0] = (uint32_t)spo_recover(&tgt_obs, NULL, NULL);
        if ((tgt_mode & TGT_MODE_LOG) != 0u) {
            tgt_put(TGT_F_LOG_RECOVER, 0u, w, 1u);
        }
    }
    if (send_estimate) {
        (void)spo_get_estimate(&tgt_obs, x, SPO_MAX_NX, z, SPO_MAX_NZ);
        w[0] = t;
        w[1] = (uint32_t)st;
        for (k = 0; k < spo_design.n_x; k++) {
            memcpy(&w[n++], &x[k], sizeof w[0]);
        }
        for (k = 0; k < spo_design.n_z; k++) {
            memcpy(&w[n++], &z[k], sizeof w[0]);
        }
        tgt_put(TGT_F_ESTIMATE, 0u, w, n);
    }
}

/* Pump the transmitter and serve the step period. */
static void tgt_service(void)
{
    (void)tgt_tx_pump();
    if (tgt_ticks != tgt_ticks_seen) {
        /* ticks missed while busy collapse into one advance to now */
        tgt_ticks_seen = tgt_ticks;
        if ((tgt_mode & TGT_MODE_PERIOD) != 0u) {
            tgt_advance((tgt_mode & TGT_MODE_EST) != 0u);
        }
        (void)tgt_tx_pump();
    }
}

/* Busy-wait while a HOLD is pending and the main loop has nothing to do:
 * loads of RAM only, which QEMU runs fast and counts exactly. */
static void tgt_wait_hold(void)
{
    while (tgt_hold_active != 0u && tgt_cmd_pending == 0u &&
           tgt_adv_requested == tgt_adv_served && tgt_ticks == tgt_ticks_seen) {
    }
}

/* The main loop with nothing to do: busy-wait through a HOLD, or sleep
 * until the next interrupt or for 1 us, whichever comes first (see the top
 * of this file). With interrupts masked, WFI still wakes on a pending
 * interrupt, so none is lost between the test and the sleep.
 *
 * Bytes still to send do not keep it awake: the UART holds TXFULL until the
 * host side has room, which QEMU's main loop learns, and the nap is what
 * lets that loop run. So while the host is slow to read, the core naps even
 * through a HOLD: its time then advances by 1 us per nap instead of at the
 * instruction rate, and the transmit ring does not overflow behind it. */
static void tgt_idle(void)
{
    uint32_t primask;
    if (tgt_hold_active != 0u && tgt_tx_pump() == 0u) {
        tgt_wait_hold();
        return;
    }
    primask = tgt_irq_save();
    if (tgt_cmd_pending == 0u && tgt_adv_requested == tgt_adv_served &&
        tgt_ticks == tgt_ticks_seen) {
        tgt_nap_arm(TGT_NAP_TICKS);
        __asm__ volatile("wfi" ::: "memory");
    }
    tgt_irq_restore(primask);
}

static void tgt_command(void)
{
    uint32_t w[2];
    switch (tgt_cmd_type) {
    case TGT_F_MODE:
        if (tgt_cmd_count >= 2u) {
            tgt_set_mode(tgt_cmd_words[0], tgt_cmd_words[1]);
        }
        break;
    case TGT_F_DIAG:
        tgt_send_diag();
        break;
    case TGT_F_INIT:
        tgt_observer_init();
        break;
    case TGT_F_PING:
        w[0] = tgt_cmd_count >= 1u ? tgt_cmd_words[0] : 0u;
        w[1] = tgt_now_us();
        tgt_put(TGT_F_PONG, 0u, w, 2u);
        break;
    default:
        break;
    }
}

/* ---- reception (UART0 RX interrupt) ----------------------------------- */

typedef struct {
    uint32_t state; /* 0: wait for sync 0, 1: wait for sync 1, 2: in a frame */
    uint32_t n;     /* bytes of the frame after the sync */
    uint32_t need;  /* its length, once count is known */
    uint8_t buf[3u + 4u * TGT_RX_MAX_WORDS + 2u];
} tgt_rx_t;

static tgt_rx_t tgt_rx;

static uint32_t tgt_word(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static void tgt_rx_pause(void)
{
    TGT_NVIC_ICER = 1u << TGT_IRQ_UART0_RX;
    tgt_rx_paused = 1u;
}

/* Let the receive ISR run again (main after a command, or the hold's end).
 * A byte QEMU latched while reception was paused has already raised its
 * interrupt status, but pend the ISR anyway: it reads while RXFULL, so a
 * spurious entry costs nothing. */
static void tgt_rx_resume(void)
{
    tgt_rx_paused = 0u;
    __asm__ volatile("" ::: "memory");
    TGT_NVIC_ISPR = 1u << TGT_IRQ_UART0_RX;
    TGT_NVIC_ISER = 1u << TGT_IRQ_UART0_RX;
}

/* Timer 1 as a one-shot, d_us from now (d_us <= TGT_HOLD_MAX_US). */
static void tgt_hold_arm(uint32_t d_us)
{
    TGT_TIMER_CTRL(TGT_TIMER1_BASE) = 0u;
    TGT_TIMER_INTSTATUS(TGT_TIMER1_BASE) = 1u;
    /* the interrupt comes RELOAD ticks after this write */
    TGT_TIMER_RELOAD(TGT_TIMER1_BASE) = d_us * TGT_TICKS_PER_US;
    TGT_TIMER_CTRL(TGT_TIMER1_BASE) = TGT_TIMER_CTRL_EN | TGT_TIMER_CTRL_IRQEN;
}

/* Receive ISR, at a HOLD frame: no further byte before t_until (wrap-safe;
 * an instant already reached changes nothing). */
static void tgt_rx_hold(uint32_t t_until)
{
    const int32_t d = (int32_t)(t_until - tgt_now_us());
    if (d <= 0) {
        return;
    }
    tgt_hold_until = t_until;
    tgt_hold_active = 1u;
    tgt_rx_pause();
    tgt_hold_arm((uint32_t)d > TGT_HOLD_MAX_US ? TGT_HOLD_MAX_US : (uint32_t)d);
}

/* The hold's end: reception resumes at its instant, also while the main
 * loop is busy in spo_advance. */
void TIMER1_Handler(void)
{
    int32_t d;
    TGT_TIMER_CTRL(TGT_TIMER1_BASE) = 0u; /* one shot */
    TGT_TIMER_INTSTATUS(TGT_TIMER1_BASE) = 1u;
    d = (int32_t)(tgt_hold_until - tgt_now_us());
    if (d > 0) {
        tgt_hold_arm((uint32_t)d > TGT_HOLD_MAX_US ? TGT_HOLD_MAX_US : (uint32_t)d);
        return;
    }
    tgt_hold_active = 0u;
    tgt_rx_resume();
}

static void tgt_rx_frame(uint32_t t_us)
{
    const uint8_t *b = tgt_rx.buf;
    const uint8_t type = b[0];
    const uint8_t node = b[1];
    const uint8_t count = b[2];
    const uint32_t len = tgt_rx.n;
    const uint16_t crc = (uint16_t)((uint16_t)b[len - 2u] | (uint16_t)((uint16_t)b[len - 1u] << 8));
    uint32_t k;

    if (tgt_crc16(0xFFFFu, b, len - 2u) != crc) {
        tgt_rx_crc_errors = tgt_rx_crc_errors + 1u;
        return;
    }
    tgt_rx_frames = tgt_rx_frames + 1u;
    if (type == TGT_F_DATA) {
        spo_real_t values[TGT_RX_MAX_WORDS];
        uint32_t w[2u + TGT_RX_MAX_WORDS];
        spo_status_t st;
        for (k = 0; k < count; k++) {
            w[2u + k] = tgt_word(&b[3u + 4u * k]);
            memcpy(&values[k], &w[2u + k], sizeof values[0]);
        }
        st = spo_receive(&tgt_obs, node, t_us, values, count);
        if ((tgt_mode & TGT_MODE_LOG) != 0u) {
            w[0] = t_us;
            w[1] = (uint32_t)st;
            (void)tgt_frame_put(TGT_F_LOG_RECV, node, w, 2u + count);
        }
        return;
    }
    if (type == TGT_F_ADVANCE) {
        tgt_adv_requested = tgt_adv_requested + 1u;
        return;
    }
    if (type == TGT_F_HOLD) {
        if (count >= 1u) {
            tgt_rx_hold(tgt_word(&b[3]));
        }
        return;
    }
    if (type < TGT_F_ADVANCE || type > TGT_F_PING || tgt_cmd_pending != 0u) {
        tgt_rx_bad = tgt_rx_bad + 1u;
        return;
    }
    tgt_cmd_type = type;
    tgt_cmd_count = count;
    for (k = 0; k < 2u; k++) {
        tgt_cmd_words[k] = k < count ? tgt_word(&b[3u + 4u * k]) : 0u;
    }
    tgt_cmd_pending = 1u;
    tgt_rx_pause();
}

static void tgt_rx_byte(uint8_t byte)
{
    switch (tgt_rx.state) {
    case 0u:
        if (byte == TGT_SYNC0) {
            tgt_rx.state = 1u;
        }
        break;
    case 1u:
        tgt_rx.state = byte == TGT_SYNC1 ? 2u : (byte == TGT_SYNC0 ? 1u : 0u);
        tgt_rx.n = 0u;
        tgt_rx.need = 3u;
        break;
    default:
        tgt_rx.buf[tgt_rx.n++] = byte;
        if (tgt_rx.n == 3u) {
            if (byte > TGT_RX_MAX_WORDS) {
                tgt_rx_bad = tgt_rx_bad + 1u;
                tgt_rx.state = 0u;
                break;
            }
            tgt_rx.need = 3u + 4u * (uint32_t)byte + 2u;
        }
        if (tgt_rx.n == tgt_rx.need) {
            /* the stamp: the instant the frame is complete */
            const uint32_t t = tgt_now_us();
            tgt_rx.state = 0u;
            tgt_rx_frame(t);
        }
        break;
    }
}

void UART0RX_Handler(void)
{
    /* Clear the status before reading: a byte that arrives after the last
     * read below raises it again and re-enters this handler. */
    TGT_UART_INTSTATUS = TGT_UART_INT_RX;
    if ((TGT_UART_STATE & TGT_UART_STATE_RXOVERRUN) != 0u) {
        TGT_UART_STATE = TGT_UART_STATE_RXOVERRUN;
        tgt_rx_overruns = tgt_rx_overruns + 1u;
    }
    while (tgt_rx_paused == 0u && (TGT_UART_STATE & TGT_UART_STATE_RXFULL) != 0u) {
        tgt_rx_byte((uint8_t)(TGT_UART_DATA & 0xFFu));
    }
}

/* ---- main ------------------------------------------------------------- */

int main(void)
{
    tgt_set_priority(TGT_IRQ_TIMER0, TGT_PRIO_TIMER0);
    tgt_set_priority(TGT_IRQ_UART0_RX, TGT_PRIO_UART_RX);
    tgt_set_priority(TGT_IRQ_TIMER1, TGT_PRIO_WAKE);
    tgt_set_priority(TGT_IRQ_DUALTIMER, TGT_PRIO_WAKE);
    TGT_SCB_SHPR3 = (TGT_SCB_SHPR3 & 0x00FFFFFFu) | (TGT_PRIO_WAKE << 24);

    tgt_clock_start();
    TGT_NVIC_ISER = (1u << TGT_IRQ_TIMER0) | (1u << TGT_IRQ_TIMER1) | (1u << TGT_IRQ_DUALTIMER);

    /* 115200 baud at 25 MHz (QEMU does not pace bytes by it, see docs) */
    TGT_UART_BAUDDIV = TGT_SYSCLK_HZ / 115200u;
    TGT_UART_CTRL = TGT_UART_CTRL_TX_EN | TGT_UART_CTRL_RX_EN | TGT_UART_CTRL_RX_INTEN;

    tgt_set_mode(TGT_MODE_PERIOD | TGT_MODE_EST, TGT_PERIOD_US);
    tgt_observer_init(); /* before the receive interrupt is enabled */
    TGT_NVIC_ISER = 1u << TGT_IRQ_UART0_RX;

    for (;;) {
        tgt_service();
        if (tgt_adv_requested != tgt_adv_served) {
            tgt_adv_served++;
            tgt_advance(1);
        } else if (tgt_cmd_pending != 0u) {
            tgt_command();
            tgt_cmd_pending = 0u;
            tgt_rx_resume();
        } else {
            tgt_idle();
        }
    }
}
