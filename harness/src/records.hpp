// What a run records, per recording instant (RecordSink): the rows of
// trace.csv (full record mode), the rows of windows.csv (decimated mode) and
// the run's figures (every mode: run.json "figures", the JSON line of the
// summary mode). Each file's columns are listed once, in one table that
// writes both its header and its rows.
#pragma once

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "roles.hpp"

namespace spoh {

// One CSV line built with std::to_chars (%.9e-equivalent, much faster than printf).
class CsvLine {
  public:
    void sci(double v);     // ",%.9e"
    void fixed6(double v);  // "%.6f" (the first column)
    void integer(int64_t v);
    void text(const std::string &s);
    void end(std::FILE *f);
    int count() const { return count_; }

  private:
    void sep();
    std::string s_;
    int count_ = 0;
};

// A CSV file whose columns are a table of (name, width, writer).
template <class Row>
struct Column {
    std::string name;
    int width;  // < 0: one scalar column `name`; else `name_0` ... `name_{width-1}`
    void (*put)(const Row &r, CsvLine &out);
};

class CsvFile {
  public:
    explicit CsvFile(const std::string &path);
    template <class Row>
    void header(const std::vector<Column<Row>> &cols) {
        CsvLine h;
        for (const auto &c : cols) {
            if (c.width < 0) h.text(c.name);
            for (int i = 0; i < c.width; ++i) h.text(c.name + "_" + std::to_string(i));
        }
        width_ = h.count();
        h.end(f_.get());
    }
    template <class Row>
    void row(const std::vector<Column<Row>> &cols, const Row &r) {
        line_ = CsvLine();
        for (const auto &c : cols) c.put(r, line_);
        if (line_.count() != width_) throw HarnessError("internal error: a row of " + path_ + " does not match its header");
        line_.end(f_.get());
    }
    void close();

  private:
    struct Closer {
        void operator()(std::FILE *f) const { std::fclose(f); }
    };
    std::string path_;
    std::unique_ptr<std::FILE, Closer> f_;
    int width_ = 0;
    CsvLine line_;
};

// trace.csv: one row per written record.
class TraceWriter : public RecordSink {
  public:
    TraceWriter(const Design &d, const std::string &path);
    void record(const Record &r) override;
    void finish() override { file_.close(); }

  private:
    std::vector<Column<Record>> cols_;
    CsvFile file_;
};

// What the summary and window figures accumulate over a stretch of records.
struct Extremes {
    int64_t records = 0, written = 0;
    double xi_min = 0, xi_max = 0, ratio_max = 0;
    int64_t xi_max_us = 0, ratio_max_us = 0;
    bool ratio_finite = true;  // false: a bound was NaN (no record at t = 0)
    bool bound_held = true;    // xi <= bound at every written record
    void add(const Record &r);
};

// The cumulative state of a run at a record: packets and firmware counters.
// Per channel, in the order of the per-channel arrays of RunCounts and Tally:
// {"slow": v[0], "fast": v[1], "input": v[2]}.
nlohmann::ordered_json per_channel(const int64_t (&v)[3]);

struct Tally {
    int64_t sent[3] = {0, 0, 0}, delivered[3] = {0, 0, 0};
    int64_t accepted = 0, rejected_node = 0, rejected_length = 0, rejected_nonfinite = 0, rejected_stale = 0;
    int64_t queue_overflows = 0, saturations = 0, harness_saturations = 0, rejected_messages = 0;
    int64_t rejected_range = 0, divergences = 0;
    int64_t mati_flag_us = 0;       // recorded time with a channel MATI flag set (the certificate's)
    int64_t mati_node_flag_us = 0;  // recorded time with a per-node MATI flag set (information)
    int64_t unwritten = 0;
    int64_t fw_tick = 0, fw_wraps = 0;  // the firmware's 32-bit tick and how often it wrapped
    int64_t last_us = -1;
    void add(const Record &r);
};

// windows.csv: per window of window_s, the extremes of |xi|_E and of its
// ratio to the bound of eqn: DISS, and the counters at its last record.
// Constant memory; one row per window.
class WindowWriter : public RecordSink {
  public:
    WindowWriter(const Design &d, const RunInfo &info, double window_s, const std::string &path);
    void record(const Record &r) override;
    void finish() override;
    int64_t windows() const { return index_; }

  private:
    struct Row {
        int64_t index, t_start_us, t_end_us;
        const Extremes &x;
        const Tally &tally;
    };
    void flush();
    int64_t window_us_, duration_us_;
    int64_t index_ = 0, current_ = -1;
    Extremes ext_;
    Tally tally_;
    std::vector<Column<Row>> cols_;
    CsvFile file_;
};

// Whether the theorem covers a case: the design is certified and the case
// keeps to the model it is certified for (its protocols, no loss,
// duplication, delay or jitter, no MIATI below and no MATI above the
// design's, v2 = 0 if the bound assumes it).
struct Coverage {
    bool design_certified = false;
    bool covered = false;
    std::string why_not;  // empty when covered
};
Coverage coverage(const Design &d, const CaseSpec &c);

// The run's figures (summary line, run.json "figures").
class RunFigures : public RecordSink {
  public:
    explicit RunFigures(const RunInfo &info) : info_(info) {}
    void record(const Record &r) override;
    // "ok"; "incomplete: ..." (some records not written, the figures are
    // over the others); or why the run failed: its figures are undefined or
    // meaningless (diverged, no record written, |xi|_E not finite).
    std::string status(const MonitorCore &m) const;
    bool failed(const MonitorCore &m) const;
    nlohmann::ordered_json json(const CaseSpec &c, const RunCounts &k, const MonitorCore &m, int64_t unpaired,
                                const Coverage &cov) const;

  private:
    const RunInfo &info_;
    Extremes all_, last_fifth_;
    Tally tally_;
    bool have_xi0_ = false;
    double xi0_ = 0, xi_final_ = 0;
    bool diverged_ = false;  // the estimate was not finite (harness)
    int64_t diverged_us_ = -1;
    bool fw_diverged_ = false;  // the firmware's divergence flag was set (non-finite or beyond range)
    int64_t fw_diverged_us_ = -1;
};

}  // namespace spoh
