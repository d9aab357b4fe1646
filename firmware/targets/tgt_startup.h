/*
 * What the startup code and the frame layer offer the application of the
 * MPS2 processor-in-the-loop images.
 */
#ifndef TGT_STARTUP_H
#define TGT_STARTUP_H

#include <stdint.h>

/* Word painted over the stack at reset (tgt_startup.c). */
#define TGT_STACK_PAINT 0x5AC3A55Cu

/* Bytes reserved for the main stack by the linker script. */
uint32_t tgt_stack_size(void);
/* Bytes at the bottom of the stack never written since reset: the stack's
 * high-water mark is tgt_stack_size() - tgt_stack_unused(). */
uint32_t tgt_stack_unused(void);

/* CRC-16/CCITT-FALSE, continued from crc (start with 0xFFFF). */
uint16_t tgt_crc16(uint16_t crc, const uint8_t *p, uint32_t n);

/* Queue one frame on the transmit ring (tgt_frame.c). The caller must not
 * be preempted by another producer: the receive ISR, or the main context
 * with interrupts masked. Returns 0 and counts a drop if it does not fit. */
int tgt_frame_put(uint8_t type, uint8_t node, const uint32_t *words, uint32_t count);
/* Main context: move queued bytes into the UART while it has room.
 * Returns the number of bytes still queued. */
uint32_t tgt_tx_pump(void);
/* Frames dropped because the ring was full. */
uint32_t tgt_tx_drops(void);
/* Write one frame straight to the UART, polling (fault reports only). */
void tgt_frame_send_direct(uint8_t type, uint8_t node, const uint32_t *words, uint32_t count);

#endif /* TGT_STARTUP_H */
