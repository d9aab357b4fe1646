// libFuzzer target: malformed datagrams to the live observer node.
//
// An input is a sequence of datagrams, each [channel byte][length, 2 bytes
// big-endian][payload]; channel byte even = SPO_PACKET, odd = SPO_TRUTH (a
// short last datagram takes what is left). They go, in order, through
// observe_datagram, exactly what the live observer does with what arrives on
// the bus: decode, check, spo_receive / spo_advance, or refuse and count.
// Nothing may crash, trip ASan/UBSan or throw; every estimate must have the
// design's dimensions, and the refusal count may only grow (abort() else).
// Built per design and firmware build (harness/fuzz.mk): `make -C harness
// fuzz` with clang's libFuzzer, `make -C harness fuzz-replay` (part of make
// test) with the plain driver replay_main.cpp over tests/harness/corpus/fuzz.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "roles.hpp"

using namespace spoh;

namespace {

const Design &design() {
    static const Design d = load_design(default_design_json());
    return d;
}

void check(bool ok) {
    if (!ok) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    const Design &d = design();
    // The timer near its wrap, so wrap handling is always on the path.
    ObserverCore core(d, 4294967295u - 1000000u, true);
    core.quiet();
    size_t i = 0;
    int32_t refused = 0;
    while (i < size) {
        const std::string channel = (data[i] & 1) ? kChTruth : kChPacket;
        size_t len = i + 2 < size ? (static_cast<size_t>(data[i + 1]) << 8 | data[i + 2]) : 0;
        i += 3;
        if (i > size) break;
        if (len > size - i) len = size - i;
        const spo_lcm::spo_estimate_t *e = observe_datagram(core, channel, data + i, len);
        i += len;
        if (e) {
            check(e->x_o.size() == static_cast<size_t>(d.n_x()) && e->z_o.size() == static_cast<size_t>(d.n_z()));
            check(e->ys_held.size() == static_cast<size_t>(d.n_ys()) && e->yf_held.size() == static_cast<size_t>(d.n_yf()));
            check(e->applied_seq.size() == d.nodes.size() && e->fate.size() == d.nodes.size());
            check(e->diverged == 0 || e->diverged == 1);
        }
        check(core.rejected_messages() >= refused);
        refused = core.rejected_messages();
    }
    return 0;
}
