#include "lcm_io.hpp"

#include <chrono>
#include <cstdio>

namespace spoh {

int64_t steady_us() {
    return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Bus::Sub::on(const lcm::ReceiveBuffer *rbuf, const std::string &channel) {
    bus->last_heard_[channel] = steady_us();
    h(channel, rbuf->data, rbuf->data_size, rbuf->recv_utime);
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
    lcm_.subscribe(channel_regex, &Sub::on, subs_.back().get());
}

void Bus::drain() {
    while (lcm_.handleTimeout(0) > 0) {
    }
}

}  // namespace spoh
