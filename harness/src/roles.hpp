// The three roles of a run and the links between them.
//
//   plant    plant simulation, sensors, network: emits packets (at arrival
//            instants), truths (at recording instants) and run headers
//   observer the firmware observer: spo_receive on every packet, spo_advance
//            to every recording instant; emits the estimate
//   monitor  pairs truth and estimate of one instant, computes the error
//            coordinates and hands each record to its sinks (trace.csv,
//            windows, SPO_ERROR, the run's figures)
//
// Each role is a core that works on the decoded message structs. A
// PlantLink carries the plant's output to the others: over an LCM bus
// (deterministic runs on memq://, live runs on udpm://, each message
// encoded and decoded), or by direct calls (decimated and summary records:
// the same plant, network, firmware and monitor code without encoding).
//
// One source per role: role_plant.cpp (with the links), role_observer.cpp,
// role_monitor.cpp.
#pragma once

#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "design.hpp"
#include "errors.hpp"
#include "fw_binding.hpp"
#include "fw_status.hpp"
#include "lcm_io.hpp"
#include "network.hpp"
#include "plant.hpp"
#include "scenario.hpp"
#include "spo_lcm/spo_error_t.hpp"
#include "spo_lcm/spo_estimate_t.hpp"
#include "spo_lcm/spo_packet_t.hpp"
#include "spo_lcm/spo_run_header_t.hpp"
#include "spo_lcm/spo_truth_t.hpp"

namespace spoh {

inline const char *kChPacket = "SPO_PACKET";
inline const char *kChTruth = "SPO_TRUTH";
inline const char *kChEstimate = "SPO_ESTIMATE";
inline const char *kChError = "SPO_ERROR";
inline const char *kChRun = "SPO_RUN";

// The observer's divergence check and the monitor's (a non-finite estimate
// is not recorded).
inline bool all_finite(const std::vector<double> &v) {
    for (double x : v) {
        if (!std::isfinite(x)) return false;
    }
    return true;
}

struct RunInfo {
    std::string scenario, case_name, slug, scenario_file, design_name, design_sha256, build, mode, record_mode;
    uint64_t seed = 0;
    int64_t duration_us = 0, record_us = 0;
    uint32_t t0_tick = 0;  // the firmware's timer at t = 0
};

struct RunCounts {
    int64_t sent[3] = {0, 0, 0};
    int64_t delivered[3] = {0, 0, 0};
    int64_t lost = 0, duplicated = 0;
};

// Where the plant's messages go.
class PlantLink {
  public:
    virtual ~PlantLink() = default;
    virtual void header(const spo_lcm::spo_run_header_t &h) = 0;
    virtual void packet(const spo_lcm::spo_packet_t &p) = 0;
    virtual void truth(const spo_lcm::spo_truth_t &t) = 0;
    // Before each delivery and record: a live plant waits for the wall clock.
    virtual void pace(int64_t /*t_us*/) {}
};

class PlantRole {
  public:
    PlantRole(const Design &d, const CaseSpec &c, const RunInfo &info, PlantLink &link);
    void run();
    const RunCounts &counts() const { return counts_; }
    void publish_header(int8_t phase, int64_t utime);

  private:
    struct Delivery {
        int64_t arrival_us;
        uint64_t order;
        spo_lcm::spo_packet_t pkt;
        bool operator>(const Delivery &o) const {
            return arrival_us != o.arrival_us ? arrival_us > o.arrival_us : order > o.order;
        }
    };
    void transmit(int64_t t_us, Channel ch);
    void send_node(int node, int64_t t_us, bool initial);
    void deliver(const Delivery &dv);
    void schedule_delivery(Delivery &&dv);
    void record(int64_t t_us);
    void update_noise_sup();

    const Design &d_;
    CaseSpec c_;
    RunInfo info_;
    PlantLink &link_;
    Plant plant_;
    OutputSchedule schedule_;
    Protocol proto_s_, proto_f_;
    std::vector<int> input_nodes_;  // nodes of u_s, which transmit at every slow instant
    std::vector<NoiseModel> noise_[2];
    std::vector<Rng> noise_rng_[2];
    Rng net_rng_;
    Vec v_cur_[2];     // noise now on the sensors (last draw for random kinds)
    Vec v_held_[2];    // noise inside the values the observer holds
    Vec y_tx_[2];      // last transmitted noisy values (what a node believes the observer holds)
    Vec y_[2];         // plant outputs now (scratch)
    std::vector<double> err_;  // per-node network-induced error (scratch, try-once-discard)
    std::vector<double> u_;    // input now (scratch)
    double v_sup_[2] = {0, 0};
    std::vector<int32_t> seq_;
    std::vector<int32_t> delivered_seq_;  // last seq published per node (-1: none)
    // Deliveries by arrival (a min-heap with std::greater; a plain vector so
    // that the earliest can be moved out rather than copied).
    std::vector<Delivery> pending_;
    uint64_t order_ = 0;
    RunCounts counts_;
    spo_lcm::spo_truth_t truth_;  // reused: its vectors keep their capacity
};

// The observer node: the firmware and what the harness knows of it.
class ObserverCore {
  public:
    ObserverCore(const Design &d, uint32_t t0_tick, bool drain_on_arrival);
    // Hand a packet to the firmware (spo_receive, stamped with its arrival
    // time). Throws HarnessError for a message the observer node refuses
    // (the caller counts it with refuse()).
    void packet(const spo_lcm::spo_packet_t &p);
    void refuse(const std::string &why, int node, int32_t seq);
    // packet(), a refusal counted rather than thrown.
    void offer(const spo_lcm::spo_packet_t &p);
    // spo_advance to t_us, then the estimate, held values and diagnostics.
    const spo_lcm::spo_estimate_t &estimate(int64_t t_us);
    int32_t rejected_messages() const { return rejected_; }
    uint32_t t0_tick() const { return t0_; }
    // No stderr line for refused messages (the fuzz target sends thousands).
    void quiet() { reject_reports_ = kMaxRejectReports; }
    // spo_recover at every recording instant where the estimate has diverged.
    void recover_on_divergence(bool on) { recover_ = on; }

  private:
    // A packet the firmware queued (spo_receive returned SPO_OK).
    struct Queued {
        int64_t t_us;  // its stamp (arrival), run clock
        int32_t seq;
    };
    void advance_to(int64_t t_us);
    void settle();
    void check_tick_span(int64_t t_us, const char *what) const;

    FwInfo fw_;
    uint32_t t0_;
    FwObserver obs_;
    bool drain_on_arrival_;
    static constexpr int32_t kMaxRejectReports = 20;
    int32_t rejected_ = 0;
    int32_t reject_reports_ = 0;
    // Which packet of each node the firmware holds, from the firmware itself
    // (settle()): per node, the packets it queued, in arrival order, until
    // its applied count and stamp (spo_node_applied) say which took effect.
    int64_t fw_t_us_ = 0;
    std::vector<std::vector<Queued>> queued_;
    std::vector<uint32_t> applied_count_;  // spo_node_applied count last seen
    uint32_t fw_accepted_ = 0, fw_stale_ = 0;  // spo_diag_t counters last seen
    std::vector<int32_t> applied_seq_, received_seq_;
    std::vector<int8_t> fate_;
    bool diverged_ = false;
    bool recover_ = false;
    spo_lcm::spo_estimate_t est_;
};

// Why the monitor did not write a record (the first cause that applies).
enum class Unwritten : int {
    kDivergence,     // the estimate is not finite
    kLost,           // a published packet never reached the observer node (live)
    kRefused,        // the observer node refused the packet
    kNonFinite,      // the firmware rejected the packet: NaN or infinity
    kRange,          // the firmware rejected the packet: outside its signal range
    kQueueOverflow,  // the firmware's reception queue was full
    kStale,          // the firmware rejected the packet as stale
    kMalformed,      // the firmware rejected the packet: node index or length
    kPending,        // the packet was still queued (not yet applied)
    kCount
};
const char *unwritten_key(Unwritten u);     // run.json / summary key
const char *unwritten_phrase(Unwritten u);  // for the line a run prints

// One recording instant as the monitor sees it.
struct Record {
    int64_t t_us;
    const spo_lcm::spo_truth_t &truth;
    const spo_lcm::spo_estimate_t &est;
    bool written;
    Unwritten why;       // when !written
    const ErrorCoords *c;  // when written
    double bound;        // right-hand side of eqn: DISS (NaN without the record at t = 0)
};

class RecordSink {
  public:
    virtual ~RecordSink() = default;
    virtual void record(const Record &r) = 0;
    virtual void finish() {}
};

class MonitorCore {
  public:
    MonitorCore(const Design &d, std::vector<RecordSink *> sinks);
    // The truth and the estimate of one recording instant.
    void pair(const spo_lcm::spo_truth_t &tr, const spo_lcm::spo_estimate_t &es);
    void finish();
    int64_t rows() const { return rows_; }
    int64_t incomplete() const;
    const int64_t *unwritten() const { return unwritten_; }
    // "a because ..., b because ..." for every cause that left records unwritten.
    std::string unwritten_causes() const;

  private:
    Unwritten why_incomplete(const spo_lcm::spo_truth_t &tr, const spo_lcm::spo_estimate_t &es) const;

    const Design &d_;
    ErrorModel model_;
    std::vector<RecordSink *> sinks_;
    ErrorInputs in_;   // reused: same sizes every record, so no allocation
    ErrorCoords out_;
    bool have_xi0_ = false;
    double xi0_ = 0;
    int64_t rows_ = 0;
    int64_t unwritten_[static_cast<int>(Unwritten::kCount)] = {};
};

// Deterministic and live runs over an LCM bus.

class BusPlantLink : public PlantLink {
  public:
    // drain: dispatch every publication at once (memq://, one process).
    BusPlantLink(Bus &bus, bool drain) : bus_(bus), drain_(drain) {}
    void header(const spo_lcm::spo_run_header_t &h) override { publish(kChRun, h); }
    // Packets wait on the bus until the next truth: the observer takes them
    // in the same order either way, and one dispatch per instant is cheaper.
    void packet(const spo_lcm::spo_packet_t &p) override { bus_.publish(kChPacket, p); }
    void truth(const spo_lcm::spo_truth_t &t) override { publish(kChTruth, t); }

  protected:
    template <class T>
    void publish(const char *ch, const T &m) {
        bus_.publish(ch, m);
        if (drain_) bus_.drain();
    }
    Bus &bus_;
    bool drain_;
};

// A live plant: paced to the wall clock times `speed`, and giving up (SPO_RUN
// phase 2, then PeerLost) when the observer's SPO_ESTIMATE or the monitor's
// SPO_ERROR stop for peer_timeout_s.
class LivePlantLink : public BusPlantLink {
  public:
    LivePlantLink(Bus &bus, double speed, double peer_timeout_s);
    void set_plant(PlantRole *p) { plant_ = p; }
    void pace(int64_t t_us) override;

  private:
    void check_peers(int64_t t_us);
    double speed_;
    PeerWatch watch_;
    int64_t wall_start_us_;
    PlantRole *plant_ = nullptr;
};

// What the observer node does with one datagram received on `channel`
// (SPO_PACKET or SPO_TRUTH): decode it, check it, hand it to the firmware,
// or refuse and count it. Returns the estimate to publish after a truth,
// nullptr otherwise. Never throws for bad input (the live observer's and the
// fuzz target's entry point).
const spo_lcm::spo_estimate_t *observe_datagram(ObserverCore &core, const std::string &channel, const void *data, size_t len);

class ObserverRole {
  public:
    ObserverRole(const Design &d, Bus &bus, bool exit_on_end, bool drain_on_arrival, uint32_t t0_tick);
    bool done() const { return done_; }
    bool aborted() const { return aborted_; }
    int32_t rejected_messages() const { return core_->rejected_messages(); }
    void recover_on_divergence(bool on) { core_->recover_on_divergence(on); }

  private:
    Bus &bus_;
    FwInfo fw_;
    std::unique_ptr<ObserverCore> core_;
    bool done_ = false, aborted_ = false;
};

class MonitorRole {
  public:
    MonitorRole(const Design &d, Bus &bus, MonitorCore &core, bool log_received);
    bool done() const { return done_; }
    bool aborted() const { return aborted_; }
    // Truths and estimates that never found their partner (a lost datagram).
    int64_t unpaired() const { return unpaired_ + static_cast<int64_t>(truths_.size() + estimates_.size()); }

  private:
    template <class T>
    void on_message(const void *data, size_t len, const char *channel, std::map<int64_t, T> &into);
    void try_pair(int64_t utime);

    const Design &d_;
    Bus &bus_;
    MonitorCore &core_;
    std::map<int64_t, spo_lcm::spo_truth_t> truths_;
    std::map<int64_t, spo_lcm::spo_estimate_t> estimates_;
    bool done_ = false, aborted_ = false;
    int64_t unpaired_ = 0;
};

// Publishes each written record on SPO_ERROR.
class ErrorPublisher : public RecordSink {
  public:
    explicit ErrorPublisher(Bus &bus) : bus_(bus) {}
    void record(const Record &r) override;

  private:
    Bus &bus_;
};

// Decimated and summary records: the roles called directly.
class DirectLink : public PlantLink {
  public:
    DirectLink(ObserverCore &obs, MonitorCore &mon) : obs_(obs), mon_(mon) {}
    void header(const spo_lcm::spo_run_header_t &) override {}
    void packet(const spo_lcm::spo_packet_t &p) override;
    void truth(const spo_lcm::spo_truth_t &t) override { mon_.pair(t, obs_.estimate(t.utime)); }

  private:
    ObserverCore &obs_;
    MonitorCore &mon_;
};

}  // namespace spoh
