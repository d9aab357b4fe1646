#include "lcm_io.hpp"

namespace spoh {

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
    subs_.push_back(std::make_unique<Sub>(Sub{std::move(h)}));
    lcm_.subscribe(channel_regex, &Sub::on, subs_.back().get());
}

void Bus::drain() {
    while (lcm_.handleTimeout(0) > 0) {
    }
}

}  // namespace spoh
