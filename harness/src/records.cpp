#include "records.hpp"

#include <charconv>
#include <cmath>
#include <limits>

namespace spoh {

// ------------------------------------------------------------------- CSV

void CsvLine::sep() {
    if (count_++ > 0) s_ += ',';
}

void CsvLine::sci(double v) {
    sep();
    char buf[40];
    const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::scientific, 9);
    s_.append(buf, r.ptr);
}

void CsvLine::fixed6(double v) {
    sep();
    char buf[64];
    const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, 6);
    s_.append(buf, r.ptr);
}

void CsvLine::integer(int64_t v) {
    sep();
    char buf[24];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    s_.append(buf, r.ptr);
}

void CsvLine::text(const std::string &t) {
    sep();
    s_ += t;
}

void CsvLine::end(std::FILE *f) {
    s_ += '\n';
    std::fwrite(s_.data(), 1, s_.size(), f);
}

CsvFile::CsvFile(const std::string &path) : path_(path) {
    f_.reset(std::fopen(path.c_str(), "w"));
    if (!f_) throw HarnessError("cannot write " + path);
    std::setvbuf(f_.get(), nullptr, _IOFBF, 1 << 16);
}

void CsvFile::close() {
    if (!f_) return;
    const bool bad = std::ferror(f_.get()) != 0;
    if (std::fclose(f_.release()) != 0 || bad) throw HarnessError("cannot write " + path_);
}

namespace {

template <class V>
void put_all(CsvLine &out, const V &v) {
    for (Eigen::Index i = 0; i < v.size(); ++i) out.sci(v(i));
}
void put_all(CsvLine &out, const std::vector<double> &v) {
    for (double x : v) out.sci(x);
}

}  // namespace

// ----------------------------------------------------------------- trace.csv

TraceWriter::TraceWriter(const Design &d, const std::string &path) : file_(path) {
    using R = Record;
    const int nx = d.n_x(), nz = d.n_z(), nys = d.n_ys(), nyf = d.n_yf(), nu = d.n_u();
    cols_ = {
        {"t", -1, [](const R &r, CsvLine &o) { o.fixed6(us_to_s(r.t_us)); }},
        {"xi_norm", -1, [](const R &r, CsvLine &o) { o.sci(r.c->xi_norm); }},
        {"diss_bound", -1, [](const R &r, CsvLine &o) { o.sci(r.bound); }},
        {"delta_x", nx, [](const R &r, CsvLine &o) { put_all(o, r.c->delta_x); }},
        {"delta_z", nz, [](const R &r, CsvLine &o) { put_all(o, r.c->delta_z); }},
        {"e_ys", nys, [](const R &r, CsvLine &o) { put_all(o, r.c->e_ys); }},
        {"e_us", nu, [](const R &r, CsvLine &o) { put_all(o, r.c->e_us); }},
        {"e_f", nyf, [](const R &r, CsvLine &o) { put_all(o, r.c->e_f); }},
        {"delta_y", nz, [](const R &r, CsvLine &o) { put_all(o, r.c->delta_y); }},
        {"x_p", nx, [](const R &r, CsvLine &o) { put_all(o, r.truth.x_p); }},
        {"z_p", nz, [](const R &r, CsvLine &o) { put_all(o, r.truth.z_p); }},
        {"x_o", nx, [](const R &r, CsvLine &o) { put_all(o, r.est.x_o); }},
        {"z_o", nz, [](const R &r, CsvLine &o) { put_all(o, r.est.z_o); }},
        {"u_s", nu, [](const R &r, CsvLine &o) { put_all(o, r.truth.u_s); }},
        {"u_held", nu, [](const R &r, CsvLine &o) { put_all(o, r.est.u_held); }},
        {"v1", nys, [](const R &r, CsvLine &o) { put_all(o, r.truth.v1); }},
        {"v2", nyf, [](const R &r, CsvLine &o) { put_all(o, r.truth.v2); }},
        {"sent_slow", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.sent[0]); }},
        {"sent_fast", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.sent[1]); }},
        {"sent_input", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.sent[2]); }},
        {"delivered_slow", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.delivered[0]); }},
        {"delivered_fast", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.delivered[1]); }},
        {"delivered_input", -1, [](const R &r, CsvLine &o) { o.integer(r.truth.delivered[2]); }},
        {"accepted", -1, [](const R &r, CsvLine &o) { o.integer(r.est.accepted); }},
        // Every reason together: the firmware's rejections and drops and the
        // messages the observer node refused.
        {"rejected", -1,
         [](const R &r, CsvLine &o) {
             const auto &e = r.est;
             o.integer(e.rejected_node + e.rejected_length + e.rejected_nonfinite + e.rejected_range + e.rejected_stale +
                       e.queue_overflows + e.rejected_messages);
         }},
        {"saturations", -1, [](const R &r, CsvLine &o) { o.integer(r.est.saturations + r.est.harness_saturations); }},
        {"rejected_range", -1, [](const R &r, CsvLine &o) { o.integer(r.est.rejected_range); }},
        {"divergences", -1, [](const R &r, CsvLine &o) { o.integer(r.est.divergences); }},
        {"fw_diverged", -1, [](const R &r, CsvLine &o) { o.integer(r.est.fw_diverged); }},
        {"mati_channel_mask", -1, [](const R &r, CsvLine &o) { o.integer(r.est.mati_channel_mask); }},
        {"mati_node_mask", -1, [](const R &r, CsvLine &o) { o.integer(r.est.mati_exceeded_mask); }},
    };
    file_.header(cols_);
}

void TraceWriter::record(const Record &r) {
    if (r.written) file_.row(cols_, r);
}

// --------------------------------------------------------- extremes, tally

void Extremes::add(const Record &r) {
    ++records;
    if (!r.written) return;
    const double xi = r.c->xi_norm;
    // A NaN, once seen, stays the maximum: the run's figures are then not finite.
    if (written++ == 0 || xi > xi_max || (std::isnan(xi) && !std::isnan(xi_max))) {
        xi_max = xi;
        xi_max_us = r.t_us;
    }
    if (written == 1 || xi < xi_min) xi_min = xi;
    if (std::isnan(r.bound)) {
        ratio_finite = false;
        bound_held = false;
        return;
    }
    // 0 / 0 (a zero error with a zero bound) is no violation.
    const double ratio = r.bound > 0 ? xi / r.bound : (xi > 0 ? std::numeric_limits<double>::infinity() : 0.0);
    if (!std::isfinite(ratio)) ratio_finite = false;
    if (written == 1 || ratio > ratio_max) {
        ratio_max = ratio;
        ratio_max_us = r.t_us;
    }
    bound_held = bound_held && xi <= r.bound;
}

void Tally::add(const Record &r) {
    for (int i = 0; i < 3; ++i) {
        sent[i] = r.truth.sent[i];
        delivered[i] = r.truth.delivered[i];
    }
    const auto &e = r.est;
    accepted = e.accepted;
    rejected_node = e.rejected_node;
    rejected_length = e.rejected_length;
    rejected_nonfinite = e.rejected_nonfinite;
    rejected_stale = e.rejected_stale;
    queue_overflows = e.queue_overflows;
    saturations = e.saturations;
    harness_saturations = e.harness_saturations;
    rejected_messages = e.rejected_messages;
    rejected_range = e.rejected_range;
    divergences = e.divergences;
    if (e.mati_channel_mask != 0 && last_us >= 0) mati_flag_us += r.t_us - last_us;
    if (e.mati_exceeded_mask != 0 && last_us >= 0) mati_node_flag_us += r.t_us - last_us;
    // Records are at most 2^31 us apart: a smaller tick than the last one is one wrap.
    if (last_us >= 0 && e.fw_t_us < fw_tick) ++fw_wraps;
    fw_tick = e.fw_t_us;
    last_us = r.t_us;
    if (!r.written) ++unwritten;
}

// --------------------------------------------------------------- windows.csv

WindowWriter::WindowWriter(const Design &, const RunInfo &info, double window_s, const std::string &path)
    : window_us_(s_to_us(window_s)), duration_us_(info.duration_us), file_(path) {
    using R = Row;
    cols_ = {
        {"window", -1, [](const R &r, CsvLine &o) { o.integer(r.index); }},
        {"t_start", -1, [](const R &r, CsvLine &o) { o.fixed6(us_to_s(r.t_start_us)); }},
        {"t_end", -1, [](const R &r, CsvLine &o) { o.fixed6(us_to_s(r.t_end_us)); }},
        {"records", -1, [](const R &r, CsvLine &o) { o.integer(r.x.records); }},
        {"written", -1, [](const R &r, CsvLine &o) { o.integer(r.x.written); }},
        {"xi_min", -1, [](const R &r, CsvLine &o) { o.sci(r.x.written ? r.x.xi_min : std::nan("")); }},
        {"xi_max", -1, [](const R &r, CsvLine &o) { o.sci(r.x.written ? r.x.xi_max : std::nan("")); }},
        {"xi_max_t", -1, [](const R &r, CsvLine &o) { o.fixed6(r.x.written ? us_to_s(r.x.xi_max_us) : std::nan("")); }},
        {"ratio_max", -1,
         [](const R &r, CsvLine &o) { o.sci(r.x.written && r.x.ratio_finite ? r.x.ratio_max : std::nan("")); }},
        {"bound_held", -1, [](const R &r, CsvLine &o) { o.integer(r.x.bound_held ? 1 : 0); }},
        {"sent_slow", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.sent[0]); }},
        {"sent_fast", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.sent[1]); }},
        {"sent_input", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.sent[2]); }},
        {"delivered_slow", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.delivered[0]); }},
        {"delivered_fast", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.delivered[1]); }},
        {"delivered_input", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.delivered[2]); }},
        {"accepted", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.accepted); }},
        {"rejected_node", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_node); }},
        {"rejected_length", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_length); }},
        {"rejected_nonfinite", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_nonfinite); }},
        {"rejected_stale", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_stale); }},
        {"queue_overflows", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.queue_overflows); }},
        {"saturations", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.saturations + r.tally.harness_saturations); }},
        {"rejected_messages", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_messages); }},
        {"unwritten", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.unwritten); }},
        {"mati_flag_time", -1, [](const R &r, CsvLine &o) { o.fixed6(us_to_s(r.tally.mati_flag_us)); }},
        {"mati_node_flag_time", -1, [](const R &r, CsvLine &o) { o.fixed6(us_to_s(r.tally.mati_node_flag_us)); }},
        {"rejected_range", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.rejected_range); }},
        {"divergences", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.divergences); }},
        {"fw_tick", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.fw_tick); }},
        {"fw_wraps", -1, [](const R &r, CsvLine &o) { o.integer(r.tally.fw_wraps); }},
    };
    if (window_us_ < 1) throw HarnessError("record.window_s must be at least 1 us");
    file_.header(cols_);
}

// Window k holds the records in (k W, (k+1) W], window 0 also t = 0: a run
// whose length is a multiple of W ends exactly at the end of a window.
void WindowWriter::record(const Record &r) {
    const int64_t k = r.t_us <= 0 ? 0 : (r.t_us - 1) / window_us_;
    if (k != current_ && current_ >= 0) flush();
    current_ = k;
    ext_.add(r);
    tally_.add(r);
}

void WindowWriter::flush() {
    const int64_t t0 = current_ * window_us_;
    const Row row{current_, t0, std::min(t0 + window_us_, duration_us_), ext_, tally_};
    file_.row(cols_, row);
    ++index_;
    ext_ = Extremes();
}

void WindowWriter::finish() {
    if (current_ >= 0) flush();
    current_ = -1;
    file_.close();
}

// ------------------------------------------------------------------ coverage

Coverage coverage(const Design &d, const CaseSpec &c) {
    Coverage cov;
    cov.design_certified = d.eps_certified && d.diss_certified;
    auto why = [&cov](const std::string &s) {
        cov.why_not = s;
        return cov;
    };
    if (!d.eps_certified) return why("design " + d.name + " is not certified (eps_certified = false: eps > eps*)");
    if (!d.diss_certified) return why("design " + d.name + " is not certified (diss.certified = false)");
    const NetworkSpec &n = c.network;
    const ProtocolKind used_s = n.slow_protocol.value_or(d.protocol_slow), used_f = n.fast_protocol.value_or(d.protocol_fast);
    if (used_s != d.protocol_slow) {
        return why(std::string("slow protocol ") + protocol_kind_name(used_s) + ", certified for " + protocol_kind_name(d.protocol_slow));
    }
    if (used_f != d.protocol_fast) {
        return why(std::string("fast protocol ") + protocol_kind_name(used_f) + ", certified for " + protocol_kind_name(d.protocol_fast));
    }
    const std::pair<const char *, double> outside[] = {{"loss", n.loss}, {"duplicate", n.duplicate}, {"delay_s", n.delay_s}, {"jitter_s", n.jitter_s}};
    for (const auto &[k, v] : outside) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%g", v);
        if (v != 0) return why(std::string("network ") + k + " = " + buf + " is outside the paper's model");
    }
    if (d.needs_miati && n.tau_miati_s && *n.tau_miati_s < d.tau_miati_s - 1e-9) return why("tau_miati_s below the design's");
    if (d.needs_miati && n.tau_miati_f && *n.tau_miati_f < d.tau_miati_f - 1e-9) return why("tau_miati_f below the design's");
    if (n.tau_mati_s && *n.tau_mati_s > d.tau_mati_s + 1e-12) return why("tau_mati_s above the design's certified MATI");
    if (n.tau_mati_f && *n.tau_mati_f > d.tau_mati_f + 1e-12) return why("tau_mati_f above the design's certified MATI");
    if (d.diss_assumes_v2_zero) {
        for (const NoiseModel &m : c.v2) {
            if (m.kind != NoiseModel::kNone) return why("the design's bound assumes v2 = 0");
        }
    }
    cov.covered = true;
    return cov;
}

// ------------------------------------------------------------------- figures

void RunFigures::record(const Record &r) {
    all_.add(r);
    // The last fifth of the run: records at t >= 4/5 of its length.
    if (r.t_us * 5 >= info_.duration_us * 4) last_fifth_.add(r);
    tally_.add(r);
    if (r.written) {
        if (r.t_us == 0) {
            xi0_ = r.c->xi_norm;
            have_xi0_ = true;
        }
        xi_final_ = r.c->xi_norm;
    }
    if (r.est.diverged && !diverged_) {
        diverged_ = true;
        diverged_us_ = r.t_us;
    }
    if (r.est.fw_diverged && !fw_diverged_) {
        fw_diverged_ = true;
        fw_diverged_us_ = r.t_us;
    }
}

std::string RunFigures::status(const MonitorCore &m) const {
    char buf[160];
    if (diverged_) {
        std::snprintf(buf, sizeof buf, "diverged at t = %.6f s: the estimate is not finite", us_to_s(diverged_us_));
        return buf;
    }

    if (all_.written == 0) return "no record written: " + m.unwritten_causes();
    if (!std::isfinite(all_.xi_max)) {
        std::snprintf(buf, sizeof buf, "|xi|_E is not finite at t = %.6f s (the plant state or a held value overflowed)",
                      us_to_s(all_.xi_max_us));
        return buf;
    }
    if (all_.written < all_.records) {
        return "incomplete: " + std::to_string(all_.records - all_.written) + " of " + std::to_string(all_.records) +
               " records not written (" + m.unwritten_causes() + ")";
    }
    return "ok";
}

bool RunFigures::failed(const MonitorCore &m) const {
    const std::string s = status(m);
    return s != "ok" && s.rfind("incomplete: ", 0) != 0;
}

namespace {
nlohmann::ordered_json num_or_null(bool have, double v) {
    if (!have || !std::isfinite(v)) return nullptr;
    return v;
}
}  // namespace

nlohmann::ordered_json per_channel(const int64_t (&v)[3]) { return {{"slow", v[0]}, {"fast", v[1]}, {"input", v[2]}}; }

nlohmann::ordered_json RunFigures::json(const CaseSpec &c, const RunCounts &k, const MonitorCore &m, int64_t unpaired,
                                        const Coverage &cov) const {
    nlohmann::ordered_json j;
    j["scenario"] = info_.scenario;
    j["case"] = c.slug;
    j["case_name"] = c.name;
    j["seed"] = info_.seed;
    j["build"] = info_.build;
    j["design"] = info_.design_name;
    j["design_sha256"] = info_.design_sha256;
    j["t0_us"] = info_.t0_tick;
    j["duration_s"] = us_to_s(info_.duration_us);
    j["record_dt_s"] = us_to_s(info_.record_us);
    j["record_mode"] = info_.record_mode;
    const bool w = all_.written > 0;
    j["ub_last_fifth"] = num_or_null(last_fifth_.written > 0, last_fifth_.xi_max);
    j["ub_whole"] = num_or_null(w, all_.xi_max);
    j["max_xi"] = num_or_null(w, all_.xi_max);
    j["max_xi_t_s"] = num_or_null(w, us_to_s(all_.xi_max_us));
    j["xi0"] = num_or_null(have_xi0_, xi0_);
    j["xi_final"] = num_or_null(w, xi_final_);
    j["design_certified"] = cov.design_certified;
    j["diss_covered"] = cov.covered;
    j["diss_not_covered_because"] = cov.covered ? nlohmann::ordered_json(nullptr) : nlohmann::ordered_json(cov.why_not);
    const bool ratio = cov.design_certified && w && all_.ratio_finite;
    j["max_ratio_diss"] = num_or_null(ratio, all_.ratio_max);
    j["max_ratio_diss_t_s"] = num_or_null(ratio, us_to_s(all_.ratio_max_us));
    j["diss_bound_held"] = cov.design_certified && w ? nlohmann::ordered_json(all_.bound_held) : nlohmann::ordered_json(nullptr);
    j["packets"] = per_channel(k.sent);
    j["delivered"] = per_channel(k.delivered);
    j["lost"] = k.lost;
    j["duplicated"] = k.duplicated;
    j["accepted"] = tally_.accepted;
    j["rejected_node"] = tally_.rejected_node;
    j["rejected_length"] = tally_.rejected_length;
    j["rejected_nonfinite"] = tally_.rejected_nonfinite;
    j["rejected_stale"] = tally_.rejected_stale;
    j["queue_overflows"] = tally_.queue_overflows;
    j["saturations"] = tally_.saturations;
    j["harness_saturations"] = tally_.harness_saturations;
    j["rejected_messages"] = tally_.rejected_messages;
    j["rejected_range"] = tally_.rejected_range;
    j["divergences"] = tally_.divergences;
    j["mati_flag_time_s"] = us_to_s(tally_.mati_flag_us);
    j["mati_node_flag_time_s"] = us_to_s(tally_.mati_node_flag_us);
    j["fw_wraps"] = tally_.fw_wraps;
    j["records"] = all_.records;
    j["records_written"] = all_.written;
    nlohmann::ordered_json un = nlohmann::ordered_json::object();
    for (int i = 0; i < static_cast<int>(Unwritten::kCount); ++i) un[unwritten_key(static_cast<Unwritten>(i))] = m.unwritten()[i];
    j["unwritten"] = un;
    j["unpaired"] = unpaired;
    j["diverged"] = diverged_;
    j["diverged_at_s"] = num_or_null(diverged_, us_to_s(diverged_us_));
    j["fw_diverged"] = fw_diverged_;
    j["fw_diverged_at_s"] = num_or_null(fw_diverged_, us_to_s(fw_diverged_us_));
    j["status"] = status(m);
    return j;
}

}  // namespace spoh
