// The command line of spo-harness: CLI11 subcommands built from one option
// table (cli.cpp), parsed into Options.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace spoh {

// What the command line asked for. The defaults below are the options'
// defaults (the help shows them); an unset optional is an option not given,
// whose default the command works out (from the scenario, the design, the
// recording period) or which overrides nothing.
struct Options {
    std::string command;  // run, live, check-log, replay or info
    std::string file;     // check-log, replay: the LCM log
    std::string role;     // live: plant, observer or monitor
    std::string scenario;
    std::vector<std::string> cases;  // run: the cases to run (none: all); live: the one case
    std::optional<std::string> out, design, record, log_out;
    std::string drain = "arrival";
    std::string url = "udpm://239.255.76.67:7667?ttl=0";
    std::optional<uint64_t> seed;
    std::optional<uint32_t> t0_us;
    std::optional<double> duration, max_packet_rate, window, peer_timeout;
    double speed = 1.0;
    double tolerance = 0.0;
    bool summary = false, allow_headerless = false;
};

// Parses argv. Every bad argument is a HarnessError with a one-line message;
// nullopt when --help printed the usage (exit 0).
std::optional<Options> parse_command_line(int argc, char **argv);

// A number as the messages print it: whole numbers in full (a 32-bit tick
// limit reads 4294967295, not 4.29497e+09), others with %g.
std::string fmt_num(double v);

}  // namespace spoh
