// The commands of spo-harness (one file each: cmd_run.cpp, cmd_live.cpp,
// cmd_replay.cpp for replay and check-log, cmd_info.cpp) and the setup that
// run and live share (cmd_setup.cpp). Each returns the process's exit status
// or throws HarnessError (bad input, status 2) or PeerLost (status 3).
#pragma once

#include <chrono>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli.hpp"
#include "design.hpp"
#include "roles.hpp"
#include "scenario.hpp"

namespace spoh {

int cmd_run(const Options &o);
int cmd_live(const Options &o);
int cmd_check_log(const Options &o);
int cmd_replay(const Options &o);
int cmd_info();

// The design.json of --design (default: the one the binary was built from),
// refused unless it is the one the compiled configuration was generated from.
Design load_checked_design(const Options &o);

RunInfo make_info(const Scenario &s, const CaseSpec &c, const Design &d, const Options &o, const std::string &mode);

const CaseSpec &find_case(const Scenario &s, const std::string &slug);

// Every case is checked (run length, signals against the design, timing,
// protocols, packet rate, initial state, record settings: what building its
// roles checks) before the first one runs, so a bad case cannot leave half a
// scenario's results behind. Returns the cases with the command line's
// overrides applied.
std::vector<CaseSpec> validate_cases(const Scenario &s, const std::vector<const CaseSpec *> &cases, const Design &d,
                                     const Options &o, const std::string &mode);

void write_json(const std::string &path, const nlohmann::ordered_json &j);

// "N records not written: a because ..., b because ..." (the true causes, each counted).
std::string unwritten_line(const MonitorCore &m);

double seconds_since(std::chrono::steady_clock::time_point t0);

}  // namespace spoh
