#include "fw_status.hpp"

extern "C" {
#include "spo/spo.h"
}

namespace spoh {

Fate fate_of_receive(int status) {
    switch (static_cast<spo_status_t>(status)) {
        case SPO_OK: return kFatePending;
        case SPO_ERR_NONFINITE: return kFateNonFinite;
        case SPO_ERR_RANGE: return kFateRange;
        case SPO_ERR_QUEUE_FULL: return kFateQueueFull;
        case SPO_ERR_STALE: return kFateStale;
        default: return kFateMalformed;  // SPO_ERR_NODE, SPO_ERR_LENGTH
    }
}

}  // namespace spoh
