/*
 * What the processor-in-the-loop replay (test_pil.py) needs beyond the
 * library's API when it loads a host build of the library through ctypes:
 * the instance size of this build and the design's configuration.
 */
#include <stddef.h>

#include "spo/spo.h"
#include "spo_design.h"

size_t pil_observer_size(void);
const spo_config_t *pil_design(void);

size_t pil_observer_size(void) { return sizeof(spo_observer_t); }

const spo_config_t *pil_design(void) { return &spo_design; }
