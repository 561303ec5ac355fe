// The NetFT box's own calibration, read from its configuration page as ATI's clients do: HTTP GET /netftapi2.xml,
// whose <cfgcpf>/<cfgcpt> are counts per force/torque unit and <scfgfu>/<scfgtu> name those units. The config may
// override it for a box that does not serve the page; where the box answers, a different value is refused.
#pragma once

#include <functional>
#include <optional>
#include <stdexcept>
#include <string>

namespace ecs_bridge::netft {

class BoxError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
// No answer at all (refused, timed out): a box still booting, worth asking again.
class BoxUnreachable : public BoxError {
 public:
  using BoxError::BoxError;
};

struct BoxCalibration {
  std::string product_name;
  double counts_per_force_unit = 0;
  double counts_per_torque_unit = 0;
  std::string force_unit;   // as the box names it: N, lbf, klbf, kN, kgf, gf
  std::string torque_unit;  // N-m, N-mm, lbf-in, lbf-ft, kN-m, kgf-cm (also Nm, Nmm, kg-cm)
  double counts_per_n = 0;   // in the bridge's units
  double counts_per_nm = 0;
};

// Newtons in one force unit, newton-metres in one torque unit; nullopt for a unit the box does not have.
std::optional<double> NewtonsPer(const std::string& force_unit);
std::optional<double> NewtonMetresPer(const std::string& torque_unit);

// The page's text -> its calibration. Throws BoxError naming the tag for a missing tag, a count that is not a finite
// positive number, or an unknown unit.
BoxCalibration ParseBoxConfiguration(const std::string& xml);

// GET http://host:port/netftapi2.xml; throws BoxUnreachable on a connection failure or a timeout, BoxError on an
// HTTP error.
std::string FetchBoxConfiguration(const std::string& host, int port, double timeout_s);

struct CountsPerUnit {
  double force = 0;   // counts per N
  double torque = 0;  // counts per N*m
  std::string source; // where they came from, for the log
};

// The counts the bridge uses. box: what the page said, or nullopt when it could not be read (why: box_error).
// override: bridge.netft.counts_per_force/_torque, both or neither. Throws BoxError when the box and the override
// disagree (relative difference over 1e-9), or when neither is there.
CountsPerUnit ResolveCalibration(const std::optional<BoxCalibration>& box, const std::string& box_error,
                                 const std::optional<double>& counts_per_force,
                                 const std::optional<double>& counts_per_torque);

// Asks the box until it answers or timeout_s of now_s() has passed (a box or twin still starting refuses the
// connection); a box that answers with an error or a page that does not parse is not asked again. nullopt with *error on failure.
std::optional<BoxCalibration> ReadBoxCalibration(const std::string& host, int port, double timeout_s,
                                                 const std::function<double()>& now_s, std::string* error);

}  // namespace ecs_bridge::netft
