/*
 * Reset and exception entry of the MPS2 images (AN386 Cortex-M4F, AN385
 * Cortex-M3 running the Cortex-M0+ build): vector table, reset handler,
 * fault reporting. The linker script (mps2_an38x.ld) places the table at
 * 0x00000000, where the core fetches the initial SP and PC (VTOR resets to 0).
 */
#include <stdint.h>
#include <string.h>

#include "tgt_mps2.h"
#include "tgt_proto.h"
#include "tgt_startup.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);
void tgt_fault_report(const uint32_t *frame);
void SysTick_Handler(void);
void TIMER0_Handler(void);
void TIMER1_Handler(void);
void DUALTIMER_Handler(void);
void UART0RX_Handler(void);

/* Words left between the paint and the reset handler's stack pointer: the
 * reset handler's own frame and the calls it makes before main. */
#define TGT_PAINT_MARGIN_WORDS 16u

void Reset_Handler(void)
{
    uint32_t *p = &_sstack;
    uint32_t *sp;

#if defined(__ARM_FP)
    /* CPACR: full access to CP10/CP11 before the first FP instruction (the
     * float library and the application use the FPU from main on). */
    TGT_SCB_CPACR |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    /* Paint the stack below the current stack pointer, so that the deepest
     * use since reset can be read back (tgt_stack_unused). */
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    while (p < sp - TGT_PAINT_MARGIN_WORDS) {
        *p++ = TGT_STACK_PAINT;
    }
    memcpy(&_sdata, &_sidata, (size_t)((char *)&_edata - (char *)&_sdata));
    memset(&_sbss, 0, (size_t)((char *)&_ebss - (char *)&_sbss));
    (void)main();
    for (;;) {
    }
}

uint32_t tgt_stack_size(void)
{
    return (uint32_t)((char *)&_estack - (char *)&_sstack);
}

uint32_t tgt_stack_unused(void)
{
    const uint32_t *p = &_sstack;
    while (p < &_estack && *p == TGT_STACK_PAINT) {
        p++;
    }
    return (uint32_t)((const char *)p - (const char *)&_sstack);
}

/* Every fault ends here with the stacked exception frame (r0-r3, r12, lr,
 * pc, xpsr) of the main stack, the only one these images use. The report
 * bypasses the transmit ring, which the fault may have interrupted. */
__attribute__((naked)) void HardFault_Handler(void)
{
    __asm__ volatile("mrs r0, msp\n\t"
                     "ldr r1, =tgt_fault_report\n\t"
                     "bx r1\n\t"
                     ".ltorg");
}

void tgt_fault_report(const uint32_t *frame)
{
    uint32_t ipsr;
    uint32_t words[4];
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    words[0] = ipsr;
    words[1] = frame[6];
    words[2] = frame[5];
#if defined(__ARM_ARCH_7M__) || defined(__ARM_ARCH_7EM__)
    words[3] = TGT_SCB_CFSR;
#else
    words[3] = 0u; /* ARMv6-M has no fault status register */
#endif
    tgt_frame_send_direct(TGT_F_FAULT, 0u, words, 4u);
    for (;;) {
    }
}

void Default_Handler(void)
{
    /* An interrupt nobody enabled: report it like a fault. */
    uint32_t zero[8] = {0};
    tgt_fault_report(zero);
}

typedef void (*tgt_vector_t)(void);
#define TGT_N_IRQ 32u /* num-irq of the AN385/AN386 NVIC in QEMU */

/* Every entry is written out: an interrupt nobody expects reaches
 * Default_Handler and is reported, not a jump to address 0. */
__attribute__((section(".isr_vector"), used)) static const tgt_vector_t tgt_vectors[16u + TGT_N_IRQ] = {
    (tgt_vector_t)(uintptr_t)&_estack, /* initial main stack pointer */
    Reset_Handler,
    Default_Handler,   /* NMI */
    HardFault_Handler, /* HardFault, and every configurable fault escalated to it */
    HardFault_Handler, /* MemManage (Armv7-M) */
    HardFault_Handler, /* BusFault (Armv7-M) */
    HardFault_Handler, /* UsageFault (Armv7-M) */
    0, /* reserved */
    0, /* reserved */
    0, /* reserved */
    0, /* reserved */
    Default_Handler,   /* SVCall */
    Default_Handler,   /* DebugMonitor (Armv7-M) */
    0, /* reserved */
    Default_Handler,   /* PendSV */
    SysTick_Handler,
    UART0RX_Handler,   /* IRQ 0: UART0 receive */
    Default_Handler, /* IRQ 1 */
    Default_Handler, /* IRQ 2 */
    Default_Handler, /* IRQ 3 */
    Default_Handler, /* IRQ 4 */
    Default_Handler, /* IRQ 5 */
    Default_Handler, /* IRQ 6 */
    Default_Handler, /* IRQ 7 */
    TIMER0_Handler,    /* IRQ 8: timer 0, the microsecond clock */
    TIMER1_Handler,    /* IRQ 9: timer 1, the end of a HOLD */
    DUALTIMER_Handler, /* IRQ 10: dual timer, the idle loop's nap */
    Default_Handler, /* IRQ 11 */
    Default_Handler, /* IRQ 12 */
    Default_Handler, /* IRQ 13 */
    Default_Handler, /* IRQ 14 */
    Default_Handler, /* IRQ 15 */
    Default_Handler, /* IRQ 16 */
    Default_Handler, /* IRQ 17 */
    Default_Handler, /* IRQ 18 */
    Default_Handler, /* IRQ 19 */
    Default_Handler, /* IRQ 20 */
    Default_Handler, /* IRQ 21 */
    Default_Handler, /* IRQ 22 */
    Default_Handler, /* IRQ 23 */
    Default_Handler, /* IRQ 24 */
    Default_Handler, /* IRQ 25 */
    Default_Handler, /* IRQ 26 */
    Default_Handler, /* IRQ 27 */
    Default_Handler, /* IRQ 28 */
    Default_Handler, /* IRQ 29 */
    Default_Handler, /* IRQ 30 */
    Default_Handler, /* IRQ 31 */
};
