// Shared types of the harness: those of basics.hpp and the Eigen aliases.
#pragma once

#include <Eigen/Dense>

#include "basics.hpp"

namespace spoh {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

}  // namespace spoh
