// LCM transport and checked encode/decode.
//
// decode() rejects a message whose byte count differs from what its type
// encodes to (short, long or with a different fingerprint), and any array
// count that is negative; callers then check the counts against the design
// before mapping arrays onto Eigen vectors.
#pragma once

#include <cmath>
#include <cstdio>
#include <exception>
#include <functional>
#include <map>
#include <lcm/lcm-cpp.hpp>
#include <memory>
#include <string>
#include <vector>

#include "common.hpp"

namespace spoh {

template <class T>
std::vector<uint8_t> encode(const T &msg) {
    const int n = msg.getEncodedSize();
    std::vector<uint8_t> buf(static_cast<size_t>(n));
    if (msg.encode(buf.data(), 0, n) != n) throw HarnessError(std::string("cannot encode ") + T::getTypeName());
    return buf;
}

template <class T>
T decode(const void *data, size_t len, const std::string &channel) {
    T msg;
    int got = -1;
    try {
        got = msg.decode(data, 0, static_cast<int>(len));
    } catch (const std::exception &) {
        got = -1;  // a negative array count makes the generated code throw
    }
    if (got < 0) {
        throw HarnessError("message on " + channel + " (" + std::to_string(len) + " bytes) is not a valid " +
                           T::getTypeName());
    }
    if (static_cast<size_t>(got) != len || msg.getEncodedSize() != got) {
        throw HarnessError("message on " + channel + " has " + std::to_string(len) + " bytes, a " +
                           T::getTypeName() + " with these counts has " + std::to_string(got));
    }
    return msg;
}

// Check one array count of a decoded message against the expected size.
inline void expect_count(int got, int want, const std::string &what) {
    if (got != want) {
        throw HarnessError(what + " has " + std::to_string(got) + " values, expected " + std::to_string(want));
    }
}

inline Vec to_vec(const std::vector<double> &v) {
    Vec out(static_cast<Eigen::Index>(v.size()));
    for (size_t i = 0; i < v.size(); ++i) out(static_cast<Eigen::Index>(i)) = v[i];
    return out;
}

inline std::vector<double> to_std(const Vec &v) { return std::vector<double>(v.data(), v.data() + v.size()); }

// One LCM instance (memq:// for deterministic runs, udpm:// for live runs)
// with an optional log file. In deterministic runs every publication is
// also written to the log, stamped with the message's simulated utime, so
// the log is byte-identical for the same seed.
class Bus {
  public:
    using Handler = std::function<void(const std::string &channel, const void *data, size_t len, int64_t recv_utime)>;

    explicit Bus(const std::string &url);
    void open_log(const std::string &path, bool log_publications);

    template <class T>
    void publish(const std::string &channel, const T &msg) {
        publish_raw(channel, msg.utime, encode(msg));
    }
    void publish_raw(const std::string &channel, int64_t utime, const std::vector<uint8_t> &buf);
    void subscribe(const std::string &channel_regex, Handler h);
    // Log one received message (live monitor), stamped recv_utime.
    void log_raw(const std::string &channel, int64_t utime, const void *data, size_t len);

    // Dispatch every queued message (memq) or wait up to timeout_ms for one
    // (udpm). An exception a handler threw is rethrown here, after LCM's C
    // dispatch has returned, and the messages still queued stay queued.
    void drain();
    int handle_timeout(int timeout_ms);
    void close_log() { log_.reset(); }
    // Steady-clock microseconds of the last message received on `channel`
    // (any subscription), -1 if none yet: how live roles notice a dead peer.
    int64_t last_heard_us(const std::string &channel) const;

  private:
    static constexpr int kSubscriptionQueue = 1 << 16;  // messages per subscription (lcm_io.cpp)
    struct Sub {
        Bus *bus;
        Handler h;
        void on(const lcm::ReceiveBuffer *rbuf, const std::string &channel);
    };
    lcm::LCM lcm_;
    std::map<std::string, int64_t> last_heard_;
    std::unique_ptr<lcm::LogFile> log_;
    bool log_publications_ = false;
    std::vector<std::unique_ptr<Sub>> subs_;
    std::exception_ptr handler_error_;  // thrown by a handler inside lcm_handle, rethrown by rethrow_handler_error()
    void rethrow_handler_error();
};

int64_t steady_us();

// A strict reader of LCM log files (check-log, replay). lcm::LogFile skips
// garbage until the next event marker and stops quietly at a truncated
// event; this reader instead throws HarnessError naming the byte offset and
// the event for a missing marker, a truncated header, channel or payload, or
// an impossible channel length.
class LogReader {
  public:
    struct Event {
        int64_t eventnum = 0, timestamp = 0;
        std::string channel;
        std::vector<uint8_t> data;
    };
    explicit LogReader(const std::string &path);
    ~LogReader();
    LogReader(const LogReader &) = delete;
    LogReader &operator=(const LogReader &) = delete;
    // false at the end of the file (exactly after the last event).
    bool next(Event &ev);
    long count() const { return count_; }

  private:
    struct Closer {
        void operator()(std::FILE *f) const { std::fclose(f); }
    };
    std::string path_;
    std::unique_ptr<std::FILE, Closer> f_;
    int64_t size_ = 0, pos_ = 0;
    long count_ = 0;
};

// Live runs: a role gives up (PeerLost) when a peer has been silent for
// timeout_s of wall time, or has not been heard at all within
// timeout_s + kStartupGraceS of the start. timeout_s <= 0 disables it.
class PeerWatch {
  public:
    static constexpr double kStartupGraceS = 5.0;
    PeerWatch(const Bus &bus, double timeout_s) : bus_(bus), timeout_s_(timeout_s), start_us_(steady_us()) {}
    // `who` names the peer that publishes `channels` (the latest of them counts).
    void check(const std::vector<std::string> &channels, const std::string &who) const;
    double timeout_s() const { return timeout_s_; }

  private:
    const Bus &bus_;
    double timeout_s_;
    int64_t start_us_;
};

}  // namespace spoh
