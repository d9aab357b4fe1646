/*
 * Peripherals of the Arm MPS2 FPGA images AN385 (Cortex-M3) and AN386
 * (Cortex-M4F) as QEMU 7.2 models them (hw/arm/mps2.c; the memory map was
 * checked with `info mtree` of qemu-system-arm 7.2): both images have the
 * same map and the same CMSDK APB peripherals, clocked by the 25 MHz SYSCLK.
 *
 *   0x40000000  CMSDK APB timer 0   IRQ 8
 *   0x40001000  CMSDK APB timer 1   IRQ 9
 *   0x40002000  CMSDK APB dual timer IRQ 10 (both halves combined)
 *   0x40004000  CMSDK APB UART 0    RX IRQ 0, TX IRQ 1 (serial0 of QEMU)
 *   0x4002F000  SCC (ID register at +0xFFC: which FPGA image)
 *   0xE000E010  SysTick, 0xE000E100 NVIC, 0xE000ED00 SCB (Armv7-M/v6-M)
 *
 * Only registers at these documented addresses are touched; every access is
 * a 32-bit word access (ARMv6-M code must not use byte accesses to the NVIC
 * priority registers, and the M0+-class image runs the same code).
 */
#ifndef TGT_MPS2_H
#define TGT_MPS2_H

#include <stdint.h>

#define TGT_SYSCLK_HZ 25000000u
#define TGT_TICKS_PER_US 25u /* SYSCLK ticks per microsecond */

#define TGT_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* CMSDK APB timer (ARM DDI0479C 4.3): 32-bit down counter at PCLK; QEMU
 * raises the interrupt when the counter goes from 1 to 0 and reloads from
 * RELOAD one tick later, so a period is RELOAD + 1 ticks. Writing RELOAD
 * also sets VALUE. */
#define TGT_TIMER0_BASE 0x40000000u
#define TGT_TIMER1_BASE 0x40001000u
#define TGT_TIMER_CTRL(b) TGT_REG((b) + 0x00u)
#define TGT_TIMER_VALUE(b) TGT_REG((b) + 0x04u)
#define TGT_TIMER_RELOAD(b) TGT_REG((b) + 0x08u)
#define TGT_TIMER_INTSTATUS(b) TGT_REG((b) + 0x0Cu) /* read: pending; write 1: clear */
#define TGT_TIMER_CTRL_EN 0x1u
#define TGT_TIMER_CTRL_IRQEN 0x8u
#define TGT_IRQ_TIMER0 8u
#define TGT_IRQ_TIMER1 9u

/* CMSDK APB dual timer (ARM DDI0479C 4.4, the SP804 register set); only
 * its first half is used, as a one-shot: LOAD sets the count, the
 * interrupt comes when it reaches 0. */
#define TGT_DUAL_BASE 0x40002000u
#define TGT_DUAL1_LOAD TGT_REG(TGT_DUAL_BASE + 0x00u)
#define TGT_DUAL1_CONTROL TGT_REG(TGT_DUAL_BASE + 0x08u)
#define TGT_DUAL1_INTCLR TGT_REG(TGT_DUAL_BASE + 0x0Cu)
#define TGT_DUAL_CTRL_ONESHOT 0x01u
#define TGT_DUAL_CTRL_SIZE32 0x02u
#define TGT_DUAL_CTRL_INTEN 0x20u
#define TGT_DUAL_CTRL_PERIODIC 0x40u /* count from LOAD, not free running */
#define TGT_DUAL_CTRL_ENABLE 0x80u
#define TGT_IRQ_DUALTIMER 10u

/* CMSDK APB UART (ARM DDI0479C 4.2): one-byte buffers each way, 8N1. QEMU
 * sets the RX interrupt status when a byte arrives (if RX_INTEN) and takes
 * the next byte from the host only once DATA has been read; the status is
 * cleared by writing 1 to INTSTATUS, not by reading DATA. */
#define TGT_UART0_BASE 0x40004000u
#define TGT_UART_DATA TGT_REG(TGT_UART0_BASE + 0x00u)
#define TGT_UART_STATE TGT_REG(TGT_UART0_BASE + 0x04u)
#define TGT_UART_CTRL TGT_REG(TGT_UART0_BASE + 0x08u)
#define TGT_UART_INTSTATUS TGT_REG(TGT_UART0_BASE + 0x0Cu)
#define TGT_UART_BAUDDIV TGT_REG(TGT_UART0_BASE + 0x10u)
#define TGT_UART_STATE_TXFULL 0x1u
#define TGT_UART_STATE_RXFULL 0x2u
#define TGT_UART_STATE_RXOVERRUN 0x8u
#define TGT_UART_CTRL_TX_EN 0x1u
#define TGT_UART_CTRL_RX_EN 0x2u
#define TGT_UART_CTRL_RX_INTEN 0x8u
#define TGT_UART_INT_RX 0x2u
#define TGT_IRQ_UART0_RX 0u

/* Serial Communication Controller: its ID register names the FPGA image. */
#define TGT_SCC_ID TGT_REG(0x4002FFFCu)

/* System control space (Armv7-M ARM B3.2; the ARMv6-M subset where used). */
#define TGT_SCB_CPUID TGT_REG(0xE000ED00u)
#define TGT_SCB_SHPR3 TGT_REG(0xE000ED20u) /* [31:24] SysTick priority */
#define TGT_SCB_CPACR TGT_REG(0xE000ED88u) /* Armv7-M with FPU only */
#define TGT_SCB_CFSR TGT_REG(0xE000ED28u)  /* Armv7-M only */
#define TGT_SYST_CSR TGT_REG(0xE000E010u)
#define TGT_SYST_RVR TGT_REG(0xE000E014u)
#define TGT_SYST_CVR TGT_REG(0xE000E018u)
#define TGT_SYST_CSR_ENABLE 0x1u
#define TGT_SYST_CSR_TICKINT 0x2u
#define TGT_SYST_CSR_CLKSOURCE 0x4u /* processor clock (SYSCLK) */
#define TGT_NVIC_ISER TGT_REG(0xE000E100u)
#define TGT_NVIC_ICER TGT_REG(0xE000E180u)
#define TGT_NVIC_ISPR TGT_REG(0xE000E200u)
#define TGT_NVIC_IPR(n) TGT_REG(0xE000E400u + 4u * ((n) / 4u))

#endif /* TGT_MPS2_H */
