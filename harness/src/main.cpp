// spo-harness: runs the firmware observer against the simulated plant and
// network. Built once per (design, firmware build); see docs/harness.md.
//
//   run       deterministic run(s) of a scenario: one folder per case, or
//             one JSON line per case (--summary)
//   live      one role of a live run over UDP multicast
//   check-log decode and check every message of an LCM log
//   replay    re-run the firmware on a log's packets and compare
//   info      the compiled design and build, as JSON
//
// The command line is cli.cpp's, each command in its cmd_*.cpp. Exit status:
// 0 done, 1 a run failed (or replay differed), 2 bad input (one line on
// stderr), 3 a live role lost a peer.
#include <cstdio>
#include <string>

#include "cli.hpp"
#include "commands.hpp"

using namespace spoh;

int main(int argc, char **argv) {
    try {
        const std::optional<Options> o = parse_command_line(argc, argv);
        if (!o) return 0;  // --help
        if (o->command == "run") return cmd_run(*o);
        if (o->command == "live") return cmd_live(*o);
        if (o->command == "check-log") return cmd_check_log(*o);
        if (o->command == "replay") return cmd_replay(*o);
        return cmd_info();
    } catch (const PeerLost &e) {
        std::fprintf(stderr, "spo-harness: error: %s\n", e.what());
        return 3;
    } catch (const HarnessError &e) {
        std::string msg = e.what();
        const auto nl = msg.find('\n');
        std::fprintf(stderr, "spo-harness: error: %s\n", msg.substr(0, nl).c_str());
        return 2;
    } catch (const std::exception &e) {
        std::fprintf(stderr, "spo-harness: internal error: %s\n", e.what());
        return 1;
    }
}
