/* Port hook of the test_isr build: spo.c is compiled with
 * -DSPO_PORT_BARRIER()=spo_test_isr_hook() and this header forced in, so
 * every ordering point of the port-hook path is a place where the test can
 * run a simulated receive interrupt (see test_isr.c). */
#ifndef SPO_TEST_ISR_HOOK_H
#define SPO_TEST_ISR_HOOK_H
void spo_test_isr_hook(void);
#endif
