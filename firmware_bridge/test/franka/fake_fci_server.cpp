// The fake FCI peer as a process of its own, for tests that start firmware_bridge's franka build against it:
//   fake_fci_server MODEL_LIBRARY X Y Z    (the end effector's start, base frame; runs until SIGINT or SIGTERM)
// SIGUSR1 triggers a reflex in the running motion.
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "fake_fci.hpp"

namespace {
volatile std::sig_atomic_t g_stop = 0;
volatile std::sig_atomic_t g_reflex = 0;
void OnSignal(int) { g_stop = 1; }
void OnReflex(int) { g_reflex = 1; }
}  // namespace

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: fake_fci_server MODEL_LIBRARY X Y Z\n");
    return 2;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGUSR1, OnReflex);
  ecs_bridge::testing::FakeFci fci(argv[1], {std::atof(argv[2]), std::atof(argv[3]), std::atof(argv[4])});
  std::printf("fake_fci_server: listening on 127.0.0.1:1337\n");
  std::fflush(stdout);
  while (!g_stop) {
    if (g_reflex) {
      g_reflex = 0;
      fci.TriggerReflex();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const auto c = fci.counts();
  std::printf("fake_fci_server: %d connects, %d moves, %d reflexes, %d recoveries; at %.4f %.4f %.4f\n", c.connects,
              c.moves, c.reflexes, c.recoveries, fci.position().x(), fci.position().y(), fci.position().z());
  return 0;
}
