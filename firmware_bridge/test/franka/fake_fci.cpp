#include "fake_fci.hpp"

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include <Eigen/Geometry>
#include <Poco/Net/DatagramSocket.h>
#include <Poco/Net/NetException.h>
#include <Poco/Net/ServerSocket.h>
#include <Poco/Net/StreamSocket.h>
#include <research_interface/robot/error.h>
#include <research_interface/robot/rbk_types.h>
#include <research_interface/robot/service_types.h>

namespace ecs_bridge::testing {

namespace ri = research_interface::robot;

// After a motion: the robot's own joint impedance holds the arm (libfranka waits for both modes to change).
void Idle(ri::RobotState& state) {
  state.robot_mode = ri::RobotMode::kIdle;
  state.motion_generator_mode = ri::MotionGeneratorMode::kIdle;
  state.controller_mode = ri::ControllerMode::kJointImpedance;
}

class ClientLink {
 public:
  Poco::Net::StreamSocket tcp;
  Poco::Net::DatagramSocket udp{Poco::Net::SocketAddress("127.0.0.1", 0)};
  Poco::Net::SocketAddress client_udp;

  void Read(void* data, size_t size) {
    auto* p = static_cast<char*>(data);
    while (size > 0) {
      const int n = tcp.receiveBytes(p, static_cast<int>(size));
      if (n <= 0) throw std::runtime_error("client closed the connection");
      p += n;
      size -= static_cast<size_t>(n);
    }
  }
  void Write(const void* data, size_t size) { tcp.sendBytes(data, static_cast<int>(size)); }

  template <typename T>
  void Respond(uint32_t id, const typename T::Response& response, size_t extra = 0) {
    typename T::template Message<typename T::Response> message(
        ri::CommandHeader(T::kCommand, id,
                          static_cast<uint32_t>(sizeof(typename T::template Message<typename T::Response>) + extra)),
        response);
    Write(&message, sizeof(message));
  }
};

FakeFci::FakeFci(const std::string& model_library, const Eigen::Vector3d& start) : start_(start) {
  std::ifstream in(model_library, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read the model library " + model_library);
  model_library_.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  // Bound and listening before the constructor returns: a client constructed right after finds the port open.
  server_.bind(Poco::Net::SocketAddress("127.0.0.1", ri::kCommandPort), true);
  server_.listen();
  thread_ = std::thread([this] { Serve(); });
}

FakeFci::~FakeFci() {
  stop_ = true;
  thread_.join();
}

Eigen::Vector3d FakeFci::position() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return start_ + q_.head<3>();
}

FakeFci::Counts FakeFci::counts() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return counts_;
}

void FakeFci::Serve() {
  while (!stop_) {
    if (!server_.poll(Poco::Timespan(0, 10000), Poco::Net::Socket::SELECT_READ)) continue;
    ClientLink link;
    link.tcp = server_.acceptConnection();
    link.tcp.setNoDelay(true);
    try {
      ServeClient(link);
    } catch (const std::exception&) {
      // The client went away (or was dropped): wait for the next one.
    }
  }
}

void FakeFci::ServeClient(ClientLink& link) {
  ri::CommandHeader header;
  link.Read(&header, sizeof(header));
  if (header.command != ri::Command::kConnect) throw std::runtime_error("expected Connect");
  std::vector<char> hello(header.size - sizeof(header));
  link.Read(hello.data(), hello.size());
  const auto* connect = reinterpret_cast<const ri::Connect::Request*>(hello.data());
  if (connect->version != ri::kVersion) throw std::runtime_error("libfranka speaks another protocol version");
  link.client_udp = Poco::Net::SocketAddress(link.tcp.peerAddress().host(), connect->udp_port);
  link.Respond<ri::Connect>(header.command_id, ri::Connect::Response(ri::Connect::Status::kSuccess));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++counts_.connects;
  }

  Eigen::Matrix<double, 7, 1> dq = Eigen::Matrix<double, 7, 1>::Zero(), tau = Eigen::Matrix<double, 7, 1>::Zero();
  ri::RobotState state{};
  state.robot_mode = ri::RobotMode::kIdle;
  state.motion_generator_mode = ri::MotionGeneratorMode::kIdle;
  state.controller_mode = ri::ControllerMode::kJointImpedance;
  state.control_command_success_rate = 1.0;
  std::array<std::pair<uint64_t, Eigen::Matrix<double, 7, 1>>, 256> reported{};  // the last states' tau_J_d
  uint32_t move_id = 0;
  bool moving = false, have_tau = false;
  constexpr double kDt = 0.001;
  auto next = std::chrono::steady_clock::now();
  while (!stop_) {
    if (drop_requested_.exchange(false)) {
      link.tcp.close();
      return;
    }
    while (link.tcp.poll(Poco::Timespan(0), Poco::Net::Socket::SELECT_READ)) {
      link.Read(&header, sizeof(header));
      std::vector<char> payload(header.size - sizeof(header));
      if (!payload.empty()) link.Read(payload.data(), payload.size());
      std::lock_guard<std::mutex> lock(mutex_);
      switch (header.command) {
        case ri::Command::kLoadModelLibrary:
          link.Respond<ri::LoadModelLibrary>(header.command_id,
                                             ri::LoadModelLibrary::Response(ri::LoadModelLibrary::Status::kSuccess),
                                             model_library_.size());
          link.Write(model_library_.data(), model_library_.size());
          break;
        case ri::Command::kSetCollisionBehavior: {
          ++counts_.collision_behaviors;
          const auto* request = reinterpret_cast<const ri::SetCollisionBehavior::Request*>(payload.data());
          counts_.collision_torque_thresholds = request->lower_torque_thresholds_acceleration;
          link.Respond<ri::SetCollisionBehavior>(
              header.command_id, ri::SetCollisionBehavior::Response(ri::SetCollisionBehavior::Status::kSuccess));
          break;
        }
        case ri::Command::kMove: {
          const auto* request = reinterpret_cast<const ri::Move::Request*>(payload.data());
          ++counts_.moves;
          move_id = header.command_id;
          moving = true;
          have_tau = false;
          state.robot_mode = ri::RobotMode::kMove;
          state.controller_mode = request->controller_mode == ri::Move::ControllerMode::kExternalController
                                      ? ri::ControllerMode::kExternalController
                                      : ri::ControllerMode::kJointImpedance;
          state.motion_generator_mode =
              static_cast<ri::MotionGeneratorMode>(static_cast<uint32_t>(request->motion_generator_mode) + 1);
          link.Respond<ri::Move>(move_id, ri::Move::Response(ri::Move::Status::kMotionStarted));
          break;
        }
        case ri::Command::kAutomaticErrorRecovery:
          ++counts_.recoveries;
          state.errors.fill(false);
          state.reflex_reason.fill(false);
          state.robot_mode = ri::RobotMode::kIdle;
          link.Respond<ri::AutomaticErrorRecovery>(
              header.command_id, ri::AutomaticErrorRecovery::Response(ri::AutomaticErrorRecovery::Status::kSuccess));
          break;
        case ri::Command::kStopMove:
          if (moving) {
            moving = false;
            Idle(state);
            link.Respond<ri::Move>(move_id, ri::Move::Response(ri::Move::Status::kPreempted));
          }
          link.Respond<ri::StopMove>(header.command_id, ri::StopMove::Response(ri::StopMove::Status::kSuccess));
          break;
        default:  // nothing else is sent by the backend; answer as the robot answers what it cannot do now
          link.Respond<ri::StopMove>(header.command_id,
                                     ri::StopMove::Response(ri::StopMove::Status::kCommandNotPossibleRejected));
      }
    }
    ri::RobotCommand command;
    while (link.udp.poll(Poco::Timespan(0), Poco::Net::Socket::SELECT_READ)) {
      Poco::Net::SocketAddress from;
      if (link.udp.receiveFrom(&command, sizeof(command), from) != static_cast<int>(sizeof(command))) continue;
      if (!moving) continue;
      const Eigen::Map<const Eigen::Matrix<double, 7, 1>> commanded(command.control.tau_J_d.data());
      std::lock_guard<std::mutex> lock(mutex_);
      // libfranka limits each command against the tau_J_d of the state it answers (message_id): the step is that.
      const auto& answered = reported[command.message_id % reported.size()];
      if (answered.first == command.message_id && have_tau) {
        counts_.max_torque_step_nm =
            std::max(counts_.max_torque_step_nm, (commanded - answered.second).cwiseAbs().maxCoeff());
      }
      tau = commanded;
      have_tau = true;
      if (command.motion.motion_generation_finished) {
        moving = false;
        ++counts_.finished_motions;
        Idle(state);
        link.Respond<ri::Move>(move_id, ri::Move::Response(ri::Move::Status::kSuccess));
      }
    }
    if (moving && reflex_requested_.exchange(false)) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++counts_.reflexes;
      moving = false;
      state.robot_mode = ri::RobotMode::kReflex;
      state.motion_generator_mode = ri::MotionGeneratorMode::kIdle;
      state.controller_mode = ri::ControllerMode::kJointImpedance;
      state.errors[static_cast<size_t>(ri::Error::kCartesianReflex)] = true;
      state.reflex_reason[static_cast<size_t>(ri::Error::kCartesianReflex)] = true;
      link.Respond<ri::Move>(move_id, ri::Move::Response(ri::Move::Status::kReflexAborted));
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      // The robot's own controller holds a stopped arm; a running motion is driven by the commanded torques.
      const Eigen::Matrix<double, 7, 1> ddq = moving ? Eigen::Matrix<double, 7, 1>(tau) : Eigen::Matrix<double, 7, 1>(-50.0 * dq);
      dq += ddq * kDt;
      q_ += dq * kDt;
      Eigen::Affine3d T = Eigen::Affine3d::Identity();
      T.translation() = start_ + q_.head<3>();
      const Eigen::Vector3d r = q_.segment<3>(3);
      if (r.norm() > 1e-12) T.linear() = Eigen::AngleAxisd(r.norm(), r.normalized()).toRotationMatrix();
      Eigen::Map<Eigen::Matrix4d>(state.O_T_EE.data()) = T.matrix();
      state.O_T_EE_d = state.O_T_EE_c = state.O_T_EE;
      Eigen::Map<Eigen::Matrix<double, 7, 1>>(state.q.data()) = q_;
      Eigen::Map<Eigen::Matrix<double, 7, 1>>(state.dq.data()) = dq;
      state.q_d = state.q;
      // The torque the robot was last told: libfranka filters and rate-limits the next command against it.
      Eigen::Map<Eigen::Matrix<double, 7, 1>>(state.tau_J_d.data()) = moving ? tau : Eigen::Matrix<double, 7, 1>::Zero();
      state.message_id++;
      reported[state.message_id % reported.size()] = {state.message_id, Eigen::Map<Eigen::Matrix<double, 7, 1>>(state.tau_J_d.data())};
    }
    link.udp.sendTo(&state, sizeof(state), link.client_udp);
    next += std::chrono::microseconds(1000);
    std::this_thread::sleep_until(next);
  }
}

}  // namespace ecs_bridge::testing
