#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>


#include "ecs_bridge/process_watch.hpp"

namespace ecs_bridge {
namespace {

// A scripted /proc: what the watched pid reads as at each sample.
struct FakeProc {
  std::optional<ProcSample> now = ProcSample{'S', 100, 7};
  ProcessWatch::Reader reader() {
    return [this](int64_t) { return now; };
  }
};

constexpr double kLimit = 1.0, kBusy = 30.0;

TEST(ProcessWatch, APeerNeverNamedGetsThePlainSilenceRule) {
  ProcessWatch watch([](int64_t) { return std::nullopt; });
  EXPECT_EQ(watch.Verdict(0.9, 0.9, kLimit, kBusy), "");
  EXPECT_EQ(watch.Verdict(1.1, 1.1, kLimit, kBusy), "silent");
}

TEST(ProcessWatch, ARunningPeerIsHeldUpNotGoneUntilTheBusyLimit) {
  FakeProc proc;
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  for (double t = 0.1; t < 29.9; t += 0.1) {
    proc.now->cpu_ticks += 1;  // it renders, say
    watch.Sample(t);
    EXPECT_EQ(watch.Verdict(t, t, kLimit, kBusy), "") << t;
  }
  watch.Sample(30.5);
  EXPECT_NE(watch.Verdict(30.5, 30.5, kLimit, kBusy).find("hung"), std::string::npos);
}

TEST(ProcessWatch, WaitingForACpuIsASignOfLife) {
  FakeProc proc;
  proc.now->state = 'R';  // runnable, no CPU given: a loaded host
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  for (double t = 0.1; t < 5.0; t += 0.1) watch.Sample(t);
  EXPECT_EQ(watch.Verdict(5.0, 5.0, kLimit, kBusy), "");
}

TEST(ProcessWatch, WakingUpIsASignOfLife) {
  FakeProc proc;  // a loop that polls every 10 ms: too little CPU for a tick, but it wakes
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  for (int i = 1; i < 30; ++i) {
    proc.now->switches = 10 * i;
    watch.Sample(0.1 * i);
  }
  EXPECT_EQ(watch.Verdict(2.9, 2.9, kLimit, kBusy), "");
}

TEST(ProcessWatch, AStoppedOrBlockedPeerIsGoneAfterTheLimit) {
  FakeProc proc;
  proc.now->state = 'T';
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  watch.Sample(0.1);
  watch.Sample(0.9);
  EXPECT_EQ(watch.Verdict(1.05, 1.05, kLimit, kBusy), "");  // the silence began with the benefit of the doubt
  watch.Sample(1.2);
  EXPECT_EQ(watch.Verdict(1.2, 1.2, kLimit, kBusy), "pid 42 is stopped");
  proc.now->state = 'S';  // asleep, never answering: a deadlock
  EXPECT_EQ(watch.Verdict(1.2, 1.2, kLimit, kBusy), "pid 42 is not running");
}

TEST(ProcessWatch, ADeadOrReplacedPeerHasExited) {
  FakeProc proc;
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  watch.Sample(0.1);
  proc.now->start_ticks = 8;  // the pid now names another process
  watch.Sample(0.2);
  EXPECT_EQ(watch.Verdict(1.1, 1.1, kLimit, kBusy), "pid 42 has exited");
  ProcessWatch zombie([](int64_t) { return ProcSample{'Z', 5, 1}; });
  zombie.SetPid(43);
  zombie.Sample(0.1);
  EXPECT_EQ(zombie.Verdict(1.1, 1.1, kLimit, kBusy), "pid 43 has exited");
}

TEST(ProcessWatch, SpeakingStartsTheNextSilenceAfresh) {
  FakeProc proc;
  ProcessWatch watch(proc.reader());
  watch.SetPid(42);
  watch.Sample(0.1);
  watch.Quiet();
  watch.Sample(5.0);
  EXPECT_EQ(watch.Verdict(5.5, 5.5, kLimit, kBusy), "");
}

TEST(ReadProc, ReadsThisProcessAndAStoppedChild) {
  const auto self = ReadProc(getpid());
  ASSERT_TRUE(self.has_value());
  EXPECT_EQ(self->state, 'R');  // reading its own stat, it runs
  EXPECT_GT(self->start_ticks, 0);
  const pid_t child = fork();
  if (child == 0) {
    for (;;) pause();
  }
  ASSERT_GT(child, 0);
  kill(child, SIGSTOP);
  waitpid(child, nullptr, WUNTRACED);
  const auto stopped = ReadProc(child);
  ASSERT_TRUE(stopped.has_value());
  EXPECT_EQ(stopped->state, 'T');
  kill(child, SIGKILL);
  waitpid(child, nullptr, 0);
  EXPECT_FALSE(ReadProc(child).has_value());
}

}  // namespace
}  // namespace ecs_bridge
