// The three roles of a run. In a deterministic run they share one memq://
// bus in one process; in a live run each is its own process on udpm://.
//
//   plant    plant simulation, sensors, network; publishes SPO_PACKET (at
//            arrival instants), SPO_TRUTH (at recording instants), SPO_RUN
//   observer the firmware observer; spo_receive on every SPO_PACKET,
//            spo_advance to every SPO_TRUTH instant; publishes SPO_ESTIMATE
//   monitor  pairs SPO_TRUTH and SPO_ESTIMATE, publishes SPO_ERROR, writes
//            trace.csv (and, live, run.lcmlog)
#pragma once

#include <cstdio>
#include <map>
#include <memory>
#include <queue>
#include <string>
#include <vector>

#include "design.hpp"
#include "errors.hpp"
#include "fw_binding.hpp"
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

struct RunInfo {
    std::string scenario, case_name, scenario_file, design_name, design_sha256, build, mode;
    uint64_t seed = 0;
    int64_t duration_us = 0, record_us = 0;
};

struct RunCounts {
    int32_t sent[3] = {0, 0, 0};
    int32_t delivered[3] = {0, 0, 0};
    int32_t lost = 0, duplicated = 0;
};

class PlantRole {
  public:
    // speed <= 0: as fast as possible (deterministic); else simulated seconds per wall second.
    // peer_timeout_s > 0 (live): give up (SPO_RUN phase 2, then PeerLost)
    // when the observer's SPO_ESTIMATE or the monitor's SPO_ERROR stop.
    PlantRole(const Design &d, const Scenario &s, const CaseSpec &c, const RunInfo &info, Bus &bus,
              bool drain_after_publish, double speed, double peer_timeout_s = 0);
    void run();
    const RunCounts &counts() const { return counts_; }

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
    void record(int64_t t_us);
    void pace(int64_t t_us);
    void publish_header(int8_t phase, int64_t utime);
    void after_publish();
    void update_noise_sup();
    void check_peers(int64_t t_us);

    const Design &d_;
    const Scenario &s_;
    CaseSpec c_;
    RunInfo info_;
    Bus &bus_;
    bool drain_;
    double speed_;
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
    double v_sup_[2] = {0, 0};
    std::vector<int32_t> seq_;
    std::vector<int32_t> delivered_seq_;  // last seq published per node (-1: none)
    std::priority_queue<Delivery, std::vector<Delivery>, std::greater<Delivery>> pending_;
    uint64_t order_ = 0;
    RunCounts counts_;
    int64_t wall_start_us_ = 0;
    PeerWatch watch_;
};

class ObserverRole {
  public:
    // drain_on_arrival: call spo_advance right after each spo_receive (a main
    // loop that drains the reception queue at once); otherwise packets wait in
    // the firmware queue until the next recording instant.
    ObserverRole(const Design &d, Bus &bus, bool exit_on_end, bool drain_on_arrival = true);
    bool done() const { return done_; }
    bool aborted() const { return aborted_; }
    int32_t rejected_messages() const { return rejected_; }

  private:
    struct Queued {
        int64_t t_us;
        int node;
        int32_t seq;
    };
    void on_packet(const void *data, size_t len);
    void on_truth(const void *data, size_t len);
    void advance_to(int64_t t_us);
    void reject(const std::string &why);

    const Design &d_;
    Bus &bus_;
    FwInfo fw_;
    std::unique_ptr<FwObserver> obs_;
    bool drain_on_arrival_;
    bool done_ = false, aborted_ = false;
    int32_t rejected_ = 0;
    // Which packet of each node the firmware holds, mirrored from its rules:
    // spo_receive queues (unless the queue is full), spo_advance applies the
    // queued packets stamped up to its instant in time order and rejects
    // those stamped before the time already processed.
    int64_t fw_t_us_ = 0;
    std::vector<Queued> queued_;
    std::vector<int32_t> applied_seq_;
    int32_t reject_reports_ = 0;
};

class MonitorRole {
  public:
    MonitorRole(const Design &d, Bus &bus, const std::string &trace_path, bool log_received);
    bool done() const { return done_; }
    bool aborted() const { return aborted_; }
    int64_t rows() const { return rows_; }
    // Paired records not written because a packet the plant published had
    // not been applied by the observer (a lost datagram, a full queue): their
    // held noise v1_held / v2_held would not be the observer's.
    int64_t incomplete() const { return incomplete_; }
    // Truths and estimates that never found their partner (a lost datagram).
    int64_t unpaired() const { return unpaired_ + static_cast<int64_t>(truths_.size() + estimates_.size()); }

  private:
    template <class T>
    void on_message(const void *data, size_t len, const char *channel, std::map<int64_t, T> &into);
    void try_pair(int64_t utime);
    void write_header();

    const Design &d_;
    Bus &bus_;
    ErrorModel model_;
    struct Closer {
        void operator()(std::FILE *f) const { std::fclose(f); }
    };
    std::unique_ptr<std::FILE, Closer> trace_;
    std::map<int64_t, spo_lcm::spo_truth_t> truths_;
    std::map<int64_t, spo_lcm::spo_estimate_t> estimates_;
    bool have_xi0_ = false;
    double xi0_ = 0;
    bool done_ = false, aborted_ = false;
    int64_t rows_ = 0, incomplete_ = 0, unpaired_ = 0;
};

}  // namespace spoh
