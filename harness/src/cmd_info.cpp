// `info`: the compiled design and build, as JSON.
#include <cstdio>

#include "commands.hpp"
#include "fw_binding.hpp"

namespace spoh {

int cmd_info() {
    const FwInfo f = firmware_info();
    nlohmann::ordered_json j;
    j["design"] = f.design_name;
    j["design_sha256"] = f.design_sha256;
    j["build"] = f.build;
    j["design_json"] = default_design_json();
    j["n_x"] = f.n_x;
    j["n_z"] = f.n_z;
    j["n_ys"] = f.n_ys;
    j["n_yf"] = f.n_yf;
    j["n_u"] = f.n_u;
    j["n_nodes"] = f.nodes.size();
    j["max_step_us"] = f.max_step_us;
    j["q_sig"] = f.q_sig;
    j["q_coef"] = f.q_coef;
    j["flow"] = f.flow;
    j["mati_us"] = {f.mati_us[0], f.mati_us[1], f.mati_us[2]};
    // packets beyond these are refused, estimates beyond them flagged (plant units)
    j["ranges"] = {{"x", f.range_x}, {"z", f.range_z}, {"y_s", f.range_ys}, {"y_f", f.range_yf}, {"u", f.range_u}};
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
}

}  // namespace spoh
