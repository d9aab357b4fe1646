// What the firmware's status codes mean to the harness. Compiled once per
// firmware build, like fw_binding.cpp, because only that translation unit may
// include spo.h (its instance struct differs between the builds).
#pragma once

#include <cstdint>

namespace spoh {

// What became of the last packet the observer node received from a node
// (spo_estimate_t.fate). The values are part of the LCM contract.
enum Fate : int8_t {
    kFateNone = -1,      // nothing received yet
    kFateApplied = 0,    // applied by spo_advance
    kFatePending = 1,    // queued, stamped after the time processed so far
    kFateNonFinite = 2,  // rejected by the firmware: NaN or infinity
    kFateRange = 3,      // rejected by the firmware: outside the configured signal range
    kFateQueueFull = 4,  // dropped by the firmware: reception queue full
    kFateStale = 5,      // rejected by the firmware: stamped before the time processed
    kFateMalformed = 6,  // rejected by the firmware: unknown node or wrong block length
    kFateRefused = 7,    // refused by the observer node before the firmware
};

// The fate of a packet from the status spo_receive returned for it
// (kFatePending for SPO_OK: queued).
Fate fate_of_receive(int status);

}  // namespace spoh
