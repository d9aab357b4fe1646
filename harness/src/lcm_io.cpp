#include "lcm_io.hpp"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <utility>

namespace spoh {

int64_t steady_us() {
    return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

LogReader::LogReader(const std::string &path) : path_(path) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) throw HarnessError("no such log file " + path);
    f_.reset(std::fopen(path.c_str(), "rb"));
    if (!f_) throw HarnessError("cannot read LCM log " + path);
    size_ = static_cast<int64_t>(std::filesystem::file_size(path, ec));
    if (ec) throw HarnessError("cannot read LCM log " + path + ": " + ec.message());
}

LogReader::~LogReader() = default;

namespace {
uint64_t be(const uint8_t *p, int n) {
    uint64_t v = 0;
    for (int i = 0; i < n; ++i) v = (v << 8) | p[i];
    return v;
}
}  // namespace

bool LogReader::next(Event &ev) {
    constexpr uint32_t kMagic = 0xEDA1DA01u;  // LCM event log marker
    constexpr int kHeader = 4 + 8 + 8 + 4 + 4;
    if (pos_ == size_) return false;
    const std::string where = path_ + ": event " + std::to_string(count_) + " at byte " + std::to_string(pos_);
    if (size_ - pos_ < kHeader) {
        throw HarnessError(where + ": truncated (" + std::to_string(size_ - pos_) + " bytes left, an event header has " +
                           std::to_string(kHeader) + ")");
    }
    uint8_t h[kHeader];
    if (std::fread(h, 1, kHeader, f_.get()) != static_cast<size_t>(kHeader)) throw HarnessError(where + ": read error");
    if (be(h, 4) != kMagic) throw HarnessError(where + ": no LCM event marker (corrupt log)");
    ev.eventnum = static_cast<int64_t>(be(h + 4, 8));
    ev.timestamp = static_cast<int64_t>(be(h + 12, 8));
    const int64_t ch_len = static_cast<int32_t>(be(h + 20, 4));
    const int64_t data_len = static_cast<int32_t>(be(h + 24, 4));
    // LCM channel names are at most 63 characters; allow some slack, never a negative length.
    if (ch_len < 1 || ch_len > 256) throw HarnessError(where + ": channel name length " + std::to_string(ch_len) + " (corrupt log)");
    if (data_len < 0) throw HarnessError(where + ": negative payload length (corrupt log)");
    const int64_t left = size_ - pos_ - kHeader;
    if (ch_len + data_len > left) {
        throw HarnessError(where + ": truncated (channel and payload need " + std::to_string(ch_len + data_len) + " bytes, " +
                           std::to_string(left) + " left)");
    }
    ev.channel.resize(static_cast<size_t>(ch_len));
    ev.data.resize(static_cast<size_t>(data_len));
    if (std::fread(&ev.channel[0], 1, ev.channel.size(), f_.get()) != ev.channel.size() ||
        (data_len > 0 && std::fread(ev.data.data(), 1, ev.data.size(), f_.get()) != ev.data.size())) {
        throw HarnessError(where + ": read error");
    }
    pos_ += kHeader + ch_len + data_len;
    ++count_;
    return true;
}

// An exception must not unwind through liblcm's C frames: it is kept and
// rethrown once lcm_handle has returned. A handler that fails once is the
// run's failure, so later handlers of the same dispatch are not called.
void Bus::Sub::on(const lcm::ReceiveBuffer *rbuf, const std::string &channel) {
    bus->last_heard_[channel] = steady_us();
    if (bus->handler_error_) return;
    try {
        h(channel, rbuf->data, rbuf->data_size, rbuf->recv_utime);
    } catch (...) {
        bus->handler_error_ = std::current_exception();
    }
}

void Bus::rethrow_handler_error() {
    if (handler_error_) std::rethrow_exception(std::exchange(handler_error_, nullptr));
}

int Bus::handle_timeout(int timeout_ms) {
    const int r = lcm_.handleTimeout(timeout_ms);
    rethrow_handler_error();
    return r;
}

int64_t Bus::last_heard_us(const std::string &channel) const {
    auto it = last_heard_.find(channel);
    return it == last_heard_.end() ? -1 : it->second;
}

void PeerWatch::check(const std::vector<std::string> &channels, const std::string &who) const {
    if (timeout_s_ <= 0) return;
    int64_t last = -1;
    for (const auto &ch : channels) last = std::max(last, bus_.last_heard_us(ch));
    const int64_t now = steady_us();
    std::string names;
    for (const auto &ch : channels) names += (names.empty() ? "" : "/") + ch;
    char buf[64];
    if (last < 0) {
        const double limit = timeout_s_ + kStartupGraceS;
        if (static_cast<double>(now - start_us_) * 1e-6 > limit) {
            std::snprintf(buf, sizeof buf, "%.1f", limit);
            throw PeerLost("nothing on " + names + " from the " + who + " within " + buf + " s of the start (is it running?)");
        }
    } else if (static_cast<double>(now - last) * 1e-6 > timeout_s_) {
        std::snprintf(buf, sizeof buf, "%.1f", timeout_s_);
        throw PeerLost("nothing on " + names + " from the " + who + " for " + buf + " s (it stopped, or its datagrams no longer arrive)");
    }
}

Bus::Bus(const std::string &url) : lcm_(url) {
    if (!lcm_.good()) throw HarnessError("cannot open LCM with URL " + url);
}

void Bus::open_log(const std::string &path, bool log_publications) {
    log_ = std::make_unique<lcm::LogFile>(path, "w");
    if (!log_->good()) throw HarnessError("cannot write LCM log " + path);
    log_publications_ = log_publications;
}

void Bus::log_raw(const std::string &channel, int64_t utime, const void *data, size_t len) {
    if (!log_) return;
    lcm::LogEvent ev;
    ev.eventnum = 0;  // assigned by the log writer
    ev.timestamp = utime;
    ev.channel = channel;
    ev.datalen = static_cast<int32_t>(len);
    ev.data = const_cast<void *>(data);
    if (log_->writeEvent(&ev) != 0) throw HarnessError("cannot write to the LCM log");
}

void Bus::publish_raw(const std::string &channel, int64_t utime, const std::vector<uint8_t> &buf) {
    if (log_publications_) log_raw(channel, utime, buf.data(), buf.size());
    if (lcm_.publish(channel, buf.data(), static_cast<unsigned>(buf.size())) != 0) {
        throw HarnessError("cannot publish on " + channel);
    }
}

void Bus::subscribe(const std::string &channel_regex, Handler h) {
    subs_.push_back(std::make_unique<Sub>(Sub{this, std::move(h)}));
    lcm::Subscription *sub = lcm_.subscribe(channel_regex, &Sub::on, subs_.back().get());
    if (sub == nullptr) throw HarnessError("cannot subscribe to " + channel_regex);
    // LCM drops a message for a subscription that already has 30 waiting (its
    // default), each subscription on its own: on a loaded machine the monitor's
    // catch-all log subscription would then lose messages its truth and estimate
    // subscriptions got, and any loss inside a role would pass for network loss.
    // A role handles its bus in one thread and keeps up on average, so a deep
    // queue only absorbs the bursts of a busy machine.
    sub->setQueueCapacity(kSubscriptionQueue);
}

void Bus::drain() {
    while (handle_timeout(0) > 0) {
    }
}

}  // namespace spoh
