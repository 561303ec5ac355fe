// firmware_bridge: the only process that talks to the arm and the F/T sensor.
//
//   ecs-bridge --config ecs_runtime/configs/twin.toml [--set bridge.guard.max_force_n=20 ...]
//
// Started by ecs-bridge (ecs_runtime/bridge_process.py), which checks the config and hands it over as flags; reads
// the key file, opens the bus, reads the F/T box's calibration from its configuration page and opens the box before
// touching the arm, then runs one loop until SIGINT or SIGTERM, when it sends the NetFT stop command and exits 0.
// On the Panda libfranka's 1 kHz callback drives it, on the wall clock; on the twin each of the twin's arm states is one tick, on twin time.
#include <poll.h>
#include <sched.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/auth.hpp"
#include "ecs_bridge/bridge.hpp"
#include "ecs_bridge/channels.hpp"
#include "ecs_bridge/config.hpp"
#include "ecs_bridge/netft_box.hpp"
#include "ecs_bridge/process_watch.hpp"
#include "ecs_lcm/fault_t.hpp"
#ifdef ECS_WITH_LIBFRANKA
#include <franka/exception.h>

#include "ecs_bridge/franka_arm.hpp"
#endif

namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

double SteadyNowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
#ifdef ECS_WITH_LIBFRANKA
int64_t WallNowUtime() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// On the Panda the control loop is real-time work: under the default scheduler a loaded host can hold it back for
// tens of milliseconds. The twin runs in lockstep and needs no priority.
void UseRealtimePriority(int priority) {
  if (priority <= 0) return;
  sched_param param{};
  param.sched_priority = priority;
  if (sched_setscheduler(0, SCHED_FIFO, &param) != 0) {
    std::fprintf(stderr, "firmware_bridge: cannot run under SCHED_FIFO %d (%s; needs root or CAP_SYS_NICE), "
                         "running under the default scheduler\n", priority, std::strerror(errno));
  } else {
    std::fprintf(stderr, "firmware_bridge: control loop under SCHED_FIFO %d\n", priority);
  }
}
#endif

// A reason not to start, on the bus as well as in the log: whoever waits for this bridge hears why it went.
void PublishStartFault(lcm::LCM& bus, int32_t code, const std::string& message) {
  const int64_t now_utime = std::chrono::duration_cast<std::chrono::microseconds>(
                                std::chrono::system_clock::now().time_since_epoch()).count();
  ecs_bridge::PublishFault(bus, code, ecs_lcm::fault_t::SEVERITY_ERROR, true, message, now_utime);
}

constexpr const char* kUsage = R"(usage: firmware_bridge --lcm.url=URL --bridge.KEY=VALUE ... (start it with ecs-bridge)

The bridge between ecs and the hardware: the arm (the twin over its LCM arm link, or a Panda via libfranka) and
the ATI NetFT F/T box (RDT over UDP). It owns the hard safety limits: a target on ECS_EE_TARGET moves the arm
only when the bridge is armed for its session, its sequence number is new, it is fresh, finite, a small step,
inside the workspace, and the force is under the limit. Otherwise the arm holds and ECS_FAULT says why.

Its settings are flags named by the config's keys, one per key of [lcm] url, [bridge] and [cell.arm], all
required but the NetFT counts per unit, which the box reports on its configuration page (netftapi2.xml) and the
flags only override. `ecs-bridge --config FILE [--set KEY=VALUE ...]` checks the config and starts this binary with them;
`ecs-bridge --print-flags` shows them.
  --help               this text
)";

#ifdef ECS_WITH_LIBFRANKA
// libfranka owns the 1 kHz loop: each of its control cycles handles LCM and runs the same Bridge::Tick.
int RunFranka(const ecs_bridge::BridgeConfig& config, lcm::LCM& bus, ecs_bridge::netft::Client& netft,
              const std::vector<uint8_t>& auth_key) {
  ecs_bridge::FrankaOptions options;
  options.robot_ip = config.robot_ip;
  options.translational_stiffness_n_per_m = config.franka.translational_stiffness_n_per_m;
  options.rotational_stiffness_nm_per_rad = config.franka.rotational_stiffness_nm_per_rad;
  options.collision_torque_threshold_nm = config.franka.collision_torque_threshold_nm;
  options.collision_force_threshold_n = config.franka.collision_force_threshold_n;
  options.enforce_realtime = config.franka.enforce_realtime;
  std::unique_ptr<ecs_bridge::FrankaArm> arm;
  try {
    arm = std::make_unique<ecs_bridge::FrankaArm>(options);
  } catch (const franka::Exception& e) {  // libfranka's messages name themselves ("libfranka: ...")
    PublishStartFault(bus, ecs_lcm::fault_t::FAULT_ARM_LINK_LOST,
                      "cannot start the Panda at " + config.robot_ip + ": " + e.what());
    return 1;
  }
  ecs_bridge::Bridge bridge(config, bus, *arm, netft, auth_key);
  netft.StartStreaming(SteadyNowS());
  try {
    arm->Run([&] {
      while (bus.handleTimeout(0) > 0) {
      }
      bridge.Tick(SteadyNowS(), WallNowUtime());
      return !g_stop.load();
    });
  } catch (const franka::Exception& e) {  // the connection is gone: a reflex does not end Run
    bridge.SetArmLinkLost(true, e.what(), WallNowUtime());
    bridge.Shutdown(WallNowUtime());
    return 1;
  }
  bridge.Shutdown(WallNowUtime());
  return 0;
}
#endif

// The twin backend: ecs-sim owns time. Each new arm state is one control tick (twin time), answered by one setpoint;
// the twin steps on only when the answer has arrived. Whether the twin is still there is judged in wall time: no
// state at all, new or repeated, for twin_link_timeout_s while this loop was running, and no sign that ecs-sim runs
// (ProcessWatch), is a lost link.
int RunTwin(const ecs_bridge::BridgeConfig& config, lcm::LCM& bus, ecs_bridge::netft::Client& netft,
            const std::vector<uint8_t>& auth_key) {
  ecs_bridge::TwinArm arm(bus, ecs_bridge::channels::kTwinArmState, ecs_bridge::channels::kTwinArmSetpoint,
                          ecs_bridge::channels::kHeartbeat);
  ecs_bridge::Bridge bridge(config, bus, arm, netft, auth_key);
  bool streaming = false;
  arm.set_on_tick([&] {
    // The box is the twin's: ask it to stream once it is there, so the request is not lost to a twin still starting.
    if (!streaming) {
      netft.StartStreaming(arm.sim_time_s());
      // At once, in twin time: the twin judges a silent bridge by the pid this carries (liveness.py).
      bridge.PublishHeartbeat(arm.utime());
    }
    streaming = true;
    if (bridge.arm_link_lost()) bridge.SetArmLinkLost(false, "", arm.utime());
    bridge.Tick(arm.sim_time_s(), arm.utime());
  });
  arm.set_on_repeat([&] { bridge.RepeatState(); });
  std::fprintf(stderr, "firmware_bridge: running, backend %s, NetFT %s:%d, lockstep with the twin (twin time)\n",
               arm.name(), config.netft.host.c_str(), config.netft.port);

  // The loop checks at least every 10 ms; a longer gap means this process was held up itself.
  ecs_bridge::SilenceTimer twin_silence(0.05);
  ecs_bridge::ProcessWatch twin_watch;
  twin_silence.Heard(SteadyNowS());
  double last_wall_heartbeat_s = SteadyNowS();
  pollfd fds[1] = {{bus.getFileno(), POLLIN, 0}};
  while (!g_stop) {
    if (::poll(fds, 1, 10) > 0 && (fds[0].revents & POLLIN)) {
      while (bus.handleTimeout(0) > 0) {
      }
    }
    const double wall = SteadyNowS();
    if (arm.TakeHeard()) {
      twin_silence.Heard(wall);
      twin_watch.Quiet();
      continue;
    }
    const double silent_s = twin_silence.Check(wall);
    twin_watch.SetPid(arm.twin_pid());
    const std::string gone = twin_watch.Judge(silent_s, config.twin_link_timeout_s, config.twin_busy_timeout_s);
    if (arm.state().valid && !bridge.arm_link_lost()) {
      if (!gone.empty()) {
        char why[256];
        std::snprintf(why, sizeof(why), "no arm state from the twin for %.0f ms of wall time (ecs-sim %s)",
                      silent_s * 1e3, gone.c_str());
        bridge.SetArmLinkLost(true, why, arm.utime());
        arm.AcceptNewTwin();
      }
    }
    // At least once a second of wall time, also while twin time runs slow or stands still (heartbeat_t: >= 1 Hz).
    if (wall - last_wall_heartbeat_s >= 1.0) {
      bridge.PublishHeartbeat(arm.utime());
      last_wall_heartbeat_s = wall;
    }
  }
  bridge.Shutdown(arm.utime());
  std::fprintf(stderr, "firmware_bridge: stopped\n");
  return 0;
}

int DoMain(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  for (const auto& arg : args) {
    if (arg == "--help" || arg == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
  }
  ecs_bridge::BridgeConfig config;
  std::vector<uint8_t> auth_key;
  try {
    config = ecs_bridge::ParseBridgeFlags(args);
    auth_key = ecs_bridge::ReadKeyFile(config.auth_key_file);
  } catch (const ecs_bridge::ConfigError& e) {
    std::fprintf(stderr, "firmware_bridge: config error: %s\n", e.what());
    return 2;
  }
#ifndef ECS_WITH_LIBFRANKA
  if (config.backend == "franka") {
    std::fprintf(stderr, "firmware_bridge: this build has no libfranka backend (configure with "
                         "-DECS_WITH_LIBFRANKA=ON where libfranka is installed)\n");
    return 2;
  }
#endif

  lcm::LCM bus(config.lcm_url);
  if (!bus.good()) {
    std::fprintf(stderr, "firmware_bridge: cannot open LCM at '%s'\n", config.lcm_url.c_str());
    return 1;
  }
  // The box's calibration before anything streams: counts in the wrong scale would be believed forces.
  std::string box_error;
  const auto box = ecs_bridge::netft::ReadBoxCalibration(config.netft.host, config.netft_box.http_port,
                                                         config.netft_box.calibration_timeout_s, SteadyNowS,
                                                         &box_error);
  try {
    const auto counts = ecs_bridge::netft::ResolveCalibration(box, box_error, config.netft_box.counts_per_force,
                                                              config.netft_box.counts_per_torque);
    config.netft.counts_per_force = counts.force;
    config.netft.counts_per_torque = counts.torque;
    std::fprintf(stderr, "firmware_bridge: NetFT calibration from %s: %.17g counts per N, %.17g per N*m\n",
                 counts.source.c_str(), counts.force, counts.torque);
  } catch (const ecs_bridge::netft::BoxError& e) {
    PublishStartFault(bus, ecs_lcm::fault_t::FAULT_FT_STATUS, std::string("NetFT calibration: ") + e.what());
    return 1;
  }
  std::unique_ptr<ecs_bridge::netft::Client> netft;
  try {
    netft = std::make_unique<ecs_bridge::netft::Client>(config.netft);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "firmware_bridge: %s\n", e.what());
    return 1;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
#ifdef ECS_WITH_LIBFRANKA
  if (config.backend == "franka") {
    UseRealtimePriority(config.realtime_priority);
    return RunFranka(config, bus, *netft, auth_key);
  }
#endif
  return RunTwin(config, bus, *netft, auth_key);
}
}  // namespace

int main(int argc, char** argv) { return DoMain(argc, argv); }
