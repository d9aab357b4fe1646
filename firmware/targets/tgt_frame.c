/*
 * Frames on UART0 (tgt_proto.h): CRC, the transmit ring, the UART pump.
 *
 * Transmission is polled from the main loop rather than interrupt driven:
 * QEMU's CMSDK UART accepts a byte as soon as the host side of the chardev
 * has room, so the ring drains at every pass of the main loop, and the
 * frames of the receive ISR (the call log) and of the main context go
 * through one ring in the order they were queued.
 */
#include <stdint.h>

#include "tgt_mps2.h"
#include "tgt_proto.h"
#include "tgt_startup.h"

#define TGT_TX_RING 4096u /* power of two; about 60 log frames */

static uint8_t tgt_tx_buf[TGT_TX_RING];
static volatile uint32_t tgt_tx_head; /* written by the producers */
static volatile uint32_t tgt_tx_tail; /* written by the pump (main) */
static uint32_t tgt_tx_dropped;

uint16_t tgt_crc16(uint16_t crc, const uint8_t *p, uint32_t n)
{
    uint32_t i;
    uint32_t k;
    for (i = 0; i < n; i++) {
        crc = (uint16_t)(crc ^ (uint16_t)((uint16_t)p[i] << 8));
        for (k = 0; k < 8u; k++) {
            crc = (crc & 0x8000u) != 0u ? (uint16_t)((uint16_t)(crc << 1) ^ 0x1021u)
                                        : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

/* Frame bytes into out[] (at least 7 + 4 * TGT_MAX_WORDS); returns the length. */
static uint32_t tgt_frame_encode(uint8_t *out, uint8_t type, uint8_t node, const uint32_t *words,
                                 uint32_t count)
{
    uint32_t n = 0;
    uint32_t k;
    uint16_t crc;
    out[n++] = TGT_SYNC0;
    out[n++] = TGT_SYNC1;
    out[n++] = type;
    out[n++] = node;
    out[n++] = (uint8_t)count;
    for (k = 0; k < count; k++) {
        out[n++] = (uint8_t)(words[k] & 0xFFu);
        out[n++] = (uint8_t)((words[k] >> 8) & 0xFFu);
        out[n++] = (uint8_t)((words[k] >> 16) & 0xFFu);
        out[n++] = (uint8_t)((words[k] >> 24) & 0xFFu);
    }
    crc = tgt_crc16(0xFFFFu, &out[2], n - 2u);
    out[n++] = (uint8_t)(crc & 0xFFu);
    out[n++] = (uint8_t)(crc >> 8);
    return n;
}

int tgt_frame_put(uint8_t type, uint8_t node, const uint32_t *words, uint32_t count)
{
    uint8_t frame[7u + 4u * TGT_MAX_WORDS];
    uint32_t len;
    uint32_t head = tgt_tx_head;
    uint32_t k;
    if (count > TGT_MAX_WORDS) {
        count = TGT_MAX_WORDS;
    }
    len = tgt_frame_encode(frame, type, node, words, count);
    if (TGT_TX_RING - (head - tgt_tx_tail) < len) {
        tgt_tx_dropped++;
        return 0;
    }
    for (k = 0; k < len; k++) {
        tgt_tx_buf[(head + k) & (TGT_TX_RING - 1u)] = frame[k];
    }
    /* the bytes are in the ring before the pump can see the new head */
    __asm__ volatile("" ::: "memory");
    tgt_tx_head = head + len;
    return 1;
}

uint32_t tgt_tx_pump(void)
{
    uint32_t tail = tgt_tx_tail;
    const uint32_t head = tgt_tx_head;
    while (tail != head && (TGT_UART_STATE & TGT_UART_STATE_TXFULL) == 0u) {
        TGT_UART_DATA = tgt_tx_buf[tail & (TGT_TX_RING - 1u)];
        tail++;
    }
    __asm__ volatile("" ::: "memory");
    tgt_tx_tail = tail;
    return head - tail;
}

uint32_t tgt_tx_drops(void) { return tgt_tx_dropped; }

void tgt_frame_send_direct(uint8_t type, uint8_t node, const uint32_t *words, uint32_t count)
{
    uint8_t frame[7u + 4u * TGT_MAX_WORDS];
    uint32_t len;
    uint32_t k;
    if (count > TGT_MAX_WORDS) {
        count = TGT_MAX_WORDS;
    }
    len = tgt_frame_encode(frame, type, node, words, count);
    for (k = 0; k < len; k++) {
        while ((TGT_UART_STATE & TGT_UART_STATE_TXFULL) != 0u) {
        }
        TGT_UART_DATA = frame[k];
    }
}
