// The command line: one table of options from which the CLI11 subcommands,
// their validators and their help are built.
//
// A bad argument is one line, `spo-harness: error: <message>`, exit status 2
// (main()), in the words the tests and the docs use: the validators throw
// their message in an ArgumentError, CLI11's own errors for a missing value
// or a missing required option are rephrased, and what CLI11 leaves over
// (an unknown option, an option of another command, a stray argument) is
// reported after parsing.
#include "cli.hpp"

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <type_traits>
#include <variant>

#include "common.hpp"

namespace spoh {

namespace {

enum class Kind { kText, kNumber, kInteger, kChoice, kFlag };
enum class Use { kOptional, kRequired, kRepeated };

// Where an option's value goes.
using Field = std::variant<std::string Options::*, std::optional<std::string> Options::*, std::vector<std::string> Options::*,
                           double Options::*, std::optional<double> Options::*, std::optional<uint64_t> Options::*,
                           std::optional<uint32_t> Options::*, bool Options::*>;

struct OptionSpec {
    const char *name;
    const char *metavar;  // usage text; for kChoice the choices, '|'-separated
    Kind kind;
    double lo, hi;        // kNumber / kInteger: the accepted range
    bool lo_open;         // kNumber: lo itself excluded
    std::map<std::string, Use> commands;
    Field field;
    const char *help;
};

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMaxTick = std::numeric_limits<uint32_t>::max();
constexpr Use kOptional = Use::kOptional, kRequired = Use::kRequired, kRepeated = Use::kRepeated;

// One table for parsing, validation and the help text.
const std::vector<OptionSpec> &options() {
    static const std::vector<OptionSpec> t = {
        {"--role", "plant|observer|monitor", Kind::kChoice, 0, 0, false, {{"live", kRequired}}, &Options::role,
         "the role this process plays"},
        {"--scenario", "FILE", Kind::kText, 0, 0, false, {{"run", kRequired}, {"live", kRequired}}, &Options::scenario,
         "the scenario (TOML)"},
        {"--case", "SLUG", Kind::kText, 0, 0, false, {{"run", kRepeated}, {"live", kRequired}}, &Options::cases,
         "a case of the scenario (run: repeatable, default every case)"},
        {"--out", "DIR", Kind::kText, 0, 0, false, {{"run", kOptional}, {"live", kOptional}}, &Options::out,
         "the results folder (run: build/runs/<scenario>; live monitor: build/live/<scenario>/<case>)"},
        {"--design", "FILE", Kind::kText, 0, 0, false, {{"run", kOptional}, {"live", kOptional}, {"replay", kOptional}},
         &Options::design, "the design.json, checked against the compiled one (default: the one this binary was built from)"},
        {"--seed", "N", Kind::kInteger, 0, kMaxSeed, false, {{"run", kOptional}, {"live", kOptional}}, &Options::seed,
         "the seed of every case"},
        {"--duration", "S", Kind::kNumber, 0, kMaxTimeS, true, {{"run", kOptional}, {"live", kOptional}}, &Options::duration,
         "the run length of every case, s"},
        {"--t0-us", "N", Kind::kInteger, 0, kMaxTick, false, {{"run", kOptional}, {"live", kOptional}, {"replay", kOptional}},
         &Options::t0_us, "the firmware's 32-bit timer at t = 0 (replay: instead of the log's)"},
        {"--max-packet-rate", "N", Kind::kNumber, 0, kInf, true, {{"run", kOptional}, {"live", kOptional}},
         &Options::max_packet_rate, "packets per simulated second a case may produce"},
        {"--drain", "arrival|record", Kind::kChoice, 0, 0, false, {{"run", kOptional}}, &Options::drain,
         "spo_advance after every reception (arrival) or only at the records"},
        {"--record", "full|decimated|summary", Kind::kChoice, 0, 0, false, {{"run", kOptional}}, &Options::record,
         "the record mode of every case"},
        {"--window", "S", Kind::kNumber, 0, kMaxTimeS, true, {{"run", kOptional}}, &Options::window,
         "the window of decimated records, s"},
        {"--summary", nullptr, Kind::kFlag, 0, 0, false, {{"run", kOptional}}, &Options::summary,
         "one JSON line per case on stdout, no files (--record summary)"},
        {"--url", "URL", Kind::kText, 0, 0, false, {{"live", kOptional}}, &Options::url,
         "the LCM URL (a udpm:// URL needs ttl=0)"},
        {"--speed", "X", Kind::kNumber, 0, kInf, true, {{"live", kOptional}}, &Options::speed,
         "simulated seconds per wall-clock second"},
        {"--peer-timeout", "S", Kind::kNumber, 0, kInf, false, {{"live", kOptional}}, &Options::peer_timeout,
         "give up when a peer is silent this long, s (default 2 s or ten recording periods; 0: never)"},
        {"--tolerance", "X", Kind::kNumber, 0, kInf, false, {{"replay", kOptional}}, &Options::tolerance,
         "the largest |estimate - logged| that passes"},
        {"--allow-headerless", nullptr, Kind::kFlag, 0, 0, false, {{"replay", kOptional}}, &Options::allow_headerless,
         "replay a log without a run header, unchecked"},
        {"--log-out", "FILE", Kind::kText, 0, 0, false, {{"replay", kOptional}}, &Options::log_out,
         "write the replay as an LCM log of its own"},
    };
    return t;
}

struct CommandSpec {
    const char *name;
    const char *positional;  // nullptr: none
    const char *help;
};
const std::vector<CommandSpec> kCommands = {
    {"run", nullptr, "deterministic run(s) of a scenario: one folder per case, or one JSON line per case (--summary)"},
    {"live", nullptr, "one role of a live run over UDP multicast"},
    {"check-log", "FILE", "decode and check every message of an LCM log"},
    {"replay", "FILE", "re-run the firmware on a log's packets and compare its estimates with the logged ones"},
    {"info", nullptr, "the compiled design and build, as JSON"},
};

// A bad argument in the harness's words. The validators throw it rather
// than return their message, to which CLI11 would prefix "NAME: ".
class ArgumentError : public CLI::ParseError {
  public:
    explicit ArgumentError(const std::string &msg) : CLI::ParseError("ArgumentError", msg, CLI::ExitCodes::ValidationError) {}
};

const OptionSpec *find_option(const std::string &name) {
    for (const auto &o : options()) {
        if (name == o.name) return &o;
    }
    return nullptr;
}

std::string choices_text(const char *metavar) {
    std::vector<std::string> c;
    std::string s(metavar);
    for (size_t i = 0, j; i <= s.size(); i = j + 1) {
        j = std::min(s.find('|', i), s.size());
        c.push_back(s.substr(i, j - i));
    }
    std::string out;
    for (size_t i = 0; i < c.size(); ++i) out += (i == 0 ? "" : i + 1 == c.size() ? " or " : ", ") + c[i];
    return out;
}

// "an integer in [0, 2^53]", "> 0", "in (0, 1000000000]": what a number
// must be, for the message and the help.
std::string range_text(const OptionSpec &o) {
    if (o.kind == Kind::kInteger) return "an integer in [" + (o.hi == kMaxSeed ? "0, 2^53" : fmt_num(o.lo) + ", " + fmt_num(o.hi)) + "]";
    if (o.hi == kInf) return (o.lo_open ? "> " : ">= ") + fmt_num(o.lo);
    return "in " + std::string(o.lo_open ? "(" : "[") + fmt_num(o.lo) + ", " + fmt_num(o.hi) + "]";
}

void validate(const OptionSpec &o, const std::string &v) {
    const std::string name = o.name;
    if (o.kind == Kind::kChoice) {
        const std::string bar = std::string("|") + o.metavar + "|";
        if (v.empty() || v.find('|') != std::string::npos || bar.find("|" + v + "|") == std::string::npos) {
            throw ArgumentError(name + " must be " + choices_text(o.metavar));
        }
        return;
    }
    if (o.kind != Kind::kNumber && o.kind != Kind::kInteger) return;
    char *end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !std::isfinite(x)) throw ArgumentError(name + " must be a number, got '" + v + "'");
    if (o.kind == Kind::kInteger) {
        if (!(x >= o.lo && x <= o.hi) || x != std::floor(x)) throw ArgumentError(name + " must be " + range_text(o));
        return;
    }
    const bool ok = (o.lo_open ? x > o.lo : x >= o.lo) && x <= o.hi;
    if (!ok) throw ArgumentError(name + " must be " + range_text(o) + ", got " + v);
}

// A validated value into its field.
void store(Options &opts, const Field &field, const std::string &v) {
    std::visit(
        [&](auto member) {
            auto &dest = opts.*member;
            using T = std::remove_reference_t<decltype(dest)>;
            if constexpr (std::is_same_v<T, std::vector<std::string>>) dest.push_back(v);
            else if constexpr (std::is_same_v<T, double> || std::is_same_v<T, std::optional<double>>) dest = std::strtod(v.c_str(), nullptr);
            else if constexpr (std::is_same_v<T, std::optional<uint64_t>> || std::is_same_v<T, std::optional<uint32_t>>) {
                dest = static_cast<typename T::value_type>(std::strtod(v.c_str(), nullptr));
            } else if constexpr (std::is_same_v<T, bool>) dest = true;  // flags are bound by add_flag
            else dest = v;
        },
        field);
}

void add_options(CLI::App &sub, const CommandSpec &c, Options &opts) {
    if (c.positional) sub.add_option(c.positional, opts.file, "the LCM log")->required()->type_name("");
    for (const auto &o : options()) {
        const auto use = o.commands.find(c.name);
        if (use == o.commands.end()) continue;
        // const: CLI11 takes a non-const string after the name for the
        // variable to bind, not for the description.
        const std::string help = std::string(o.help) + (o.kind == Kind::kNumber || o.kind == Kind::kInteger ? "; must be " + range_text(o) : "");
        CLI::Option *opt;
        if (o.kind == Kind::kFlag) {
            opt = sub.add_flag(o.name, opts.*std::get<bool Options::*>(o.field), help);
        } else {
            opt = sub.add_option(o.name, help);
            opt->type_name(o.metavar);
            opt->check(CLI::Validator([&o](std::string &v) { validate(o, v); return std::string(); }, ""));
            opt->each([&o, &opts](const std::string &v) { store(opts, o.field, v); });
            // The help shows the defaults Options starts from.
            static const Options defaults;
            if (auto m = std::get_if<std::string Options::*>(&o.field); m && !(defaults.*(*m)).empty()) opt->default_str(defaults.*(*m));
            if (auto m = std::get_if<double Options::*>(&o.field)) opt->default_str(fmt_num(defaults.*(*m)));
        }
        // Repeats are counted after parsing (check_parsed), so that a second
        // --seed is reported in the harness's words, not CLI11's.
        opt->multi_option_policy(use->second == kRepeated ? CLI::MultiOptionPolicy::TakeAll : CLI::MultiOptionPolicy::TakeLast);
        if (use->second == kRequired) opt->required();
    }
}

bool looks_like_option(const std::string &a) {
    // "-1" is a (misplaced) number, as CLI11 reads it.
    return a.size() > 1 && a[0] == '-' && !(a[1] >= '0' && a[1] <= '9');
}

// What CLI11 accepts but the harness does not: an unknown command, an
// unknown option or one of another command, a stray argument, an option
// given twice.
void check_parsed(const CLI::App &app, const CLI::App *sub) {
    const std::vector<std::string> before = app.remaining();
    if (!before.empty()) throw HarnessError("unknown command '" + before.front() + "'");
    if (!sub) throw HarnessError("missing command");
    const std::string cmd = sub->get_name();
    const std::vector<std::string> rest = sub->remaining();
    if (!rest.empty()) {
        const std::string &a = rest.front();
        if (!looks_like_option(a)) throw HarnessError(cmd + ": unexpected argument '" + a + "'");
        const std::string name = a.substr(0, a.find('='));
        if (find_option(name)) throw HarnessError(cmd + " takes no option " + name);
        throw HarnessError("unknown option " + a);
    }
    for (const auto &o : options()) {
        const auto use = o.commands.find(cmd);
        if (use == o.commands.end() || use->second == kRepeated) continue;
        if (sub->get_option(o.name)->count() > 1) throw HarnessError(std::string("option ") + o.name + " given more than once");
    }
}

// CLI11's RequiredError names the missing option in its own words; the
// first required one not given is found again here.
std::string missing_text(const CLI::App *sub) {
    const std::string cmd = sub->get_name();
    for (const auto &c : kCommands) {
        if (cmd == c.name && c.positional && sub->get_option(c.positional)->count() == 0) return cmd + " needs one " + c.positional;
    }
    for (const auto &o : options()) {
        const auto use = o.commands.find(cmd);
        if (use == o.commands.end() || use->second != kRequired || sub->get_option(o.name)->count() > 0) continue;
        return cmd + " needs " + o.name + (o.metavar ? std::string(" ") + o.metavar : "");
    }
    return "";
}

}  // namespace

std::string fmt_num(double v) {
    char buf[32];
    if (v == std::floor(v) && std::fabs(v) < 1e15) std::snprintf(buf, sizeof buf, "%.0f", v);
    else std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
}

std::optional<Options> parse_command_line(int argc, char **argv) {
    Options opts;
    CLI::App app("Runs the firmware observer against the simulated plant and network (docs/harness.md).", "spo-harness");
    // Left-over arguments are reported by check_parsed (inherited by the
    // subcommands added below); one command per call, so that a log file
    // named like a command is still a file.
    app.allow_extras();
    app.require_subcommand(0, 1);
    for (const auto &c : kCommands) add_options(*app.add_subcommand(c.name, c.help), c, opts);
    app.footer("spo-harness COMMAND --help lists the options of a command.");
    auto selected = [&app]() -> const CLI::App * {
        const auto subs = app.get_subcommands();
        return subs.empty() ? nullptr : subs.front();
    };
    try {
        app.parse(argc, argv);
        check_parsed(app, selected());
    } catch (const CLI::CallForHelp &e) {
        app.exit(e);
        return std::nullopt;
    } catch (const CLI::CallForAllHelp &e) {
        app.exit(e);
        return std::nullopt;
    } catch (const ArgumentError &e) {
        throw HarnessError(e.what());
    } catch (const CLI::RequiredError &e) {
        // A left-over argument first: it may be the required option misspelt.
        check_parsed(app, selected());
        const std::string m = missing_text(selected());
        throw HarnessError(m.empty() ? e.what() : m);
    } catch (const CLI::ArgumentMismatch &e) {
        // The arguments ended before an option's value: the option is the last one.
        const std::string last = argv[argc - 1];
        throw HarnessError(find_option(last) ? "option " + last + " needs a value" : e.what());
    } catch (const CLI::ParseError &e) {
        throw HarnessError(e.what());
    }
    opts.command = selected()->get_name();
    return opts;
}

}  // namespace spoh
