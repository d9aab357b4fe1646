/*
 * The serial protocol between a processor-in-the-loop image and its host
 * driver (firmware/tools/pil_driver.py mirrors every value; docs/firmware.md,
 * "On a Cortex-M (QEMU)").
 *
 * Frame, both directions:
 *   0xA5 0x5A | type | node | count | count x 4-byte word, little endian | CRC
 * CRC: CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection,
 * no final XOR) over type .. the last word, sent low byte first. Two sync
 * bytes so that a receiver that lost its place resynchronises at the next
 * frame; the CRC catches what the sync does not.
 *
 * A DATA frame carries one packet: node = spo node index, words = the
 * values as the library's spo_real_t (float32 bits in the float build,
 * Q(q_sig) int32 in fixed point).
 */
#ifndef TGT_PROTO_H
#define TGT_PROTO_H

#define TGT_SYNC0 0xA5u
#define TGT_SYNC1 0x5Au
#define TGT_PROTO_VERSION 1u
#define TGT_MAX_WORDS 24u    /* longest frame either way (an ESTIMATE of 10 + 10 states) */
#define TGT_RX_MAX_WORDS 16u /* longest frame the target accepts */

/* host -> target */
#define TGT_F_DATA 0x01u    /* node, values: spo_receive at frame completion (RX ISR) */
#define TGT_F_ADVANCE 0x10u /* spo_advance to the timer's time now, reply ESTIMATE */
#define TGT_F_HOLD 0x11u    /* [t_us]: take no further byte before the timer reaches t_us */
#define TGT_F_MODE 0x12u    /* [flags, period_us]: TGT_MODE_* */
#define TGT_F_DIAG 0x13u    /* reply DIAG */
#define TGT_F_INIT 0x14u    /* spo_init at the timer's time now, reply INFO */
#define TGT_F_PING 0x15u    /* [seq]: reply PONG once everything before it is done */

#define TGT_MODE_PERIOD 0x1u /* spo_advance every period_us (SysTick) */
#define TGT_MODE_LOG 0x2u    /* call log: LOG_* frame for every library call */
#define TGT_MODE_EST 0x4u    /* ESTIMATE after every periodic advance */

/* target -> host */
#define TGT_F_INFO 0x80u        /* see tgt_send_info */
#define TGT_F_LOG_INIT 0x81u    /* [t0_us, status] */
#define TGT_F_LOG_RECV 0x82u    /* node, [t_us, status, values...] */
#define TGT_F_LOG_ADVANCE 0x83u /* [t_us] (logged before the call) */
#define TGT_F_LOG_RECOVER 0x84u /* [status] */
#define TGT_F_ESTIMATE 0x90u    /* [t_us, status of spo_advance, x..., z...] */
#define TGT_F_DIAG_REPLY 0x91u  /* see tgt_send_diag */
#define TGT_F_PONG 0x92u        /* [seq, t_us] */
#define TGT_F_FAULT 0xEEu       /* [ipsr, pc, lr, cfsr]: a fault handler ran */

#endif /* TGT_PROTO_H */
