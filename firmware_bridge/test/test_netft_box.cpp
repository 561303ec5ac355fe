// The NetFT box's calibration from its configuration page (netftapi2.xml), and the override rule.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <string>

#include "ecs_bridge/netft_box.hpp"

namespace ecs_bridge::netft {
namespace {

// The tags as a real box writes them (units N and N-mm are a common ATI setting), inside other tags it also has.
std::string Page(const std::string& cpf = "1000000", const std::string& cpt = "1000", const std::string& fu = "N",
                 const std::string& tu = "N-mm") {
  return "<?xml version=\"1.0\"?>\n<netft><setserial>FT12345</setserial><prodname>Net F/T Mini45</prodname>"
         "<cfgcpf>" + cpf + "</cfgcpf><cfgcpt>" + cpt + "</cfgcpt><scfgfu>" + fu + "</scfgfu><scfgtu> " + tu +
         "\n</scfgtu><runrate>7000</runrate></netft>";
}

void ExpectBoxError(const std::string& xml, const std::string& fragment) {
  try {
    ParseBoxConfiguration(xml);
    FAIL() << "no error; expected one naming " << fragment;
  } catch (const BoxError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(NetFtBox, ReadsTheCalibrationInTheBridgesUnits) {
  const BoxCalibration c = ParseBoxConfiguration(Page());
  EXPECT_EQ(c.product_name, "Net F/T Mini45");
  EXPECT_EQ(c.force_unit, "N");
  EXPECT_EQ(c.torque_unit, "N-mm");
  EXPECT_DOUBLE_EQ(c.counts_per_n, 1e6);
  EXPECT_DOUBLE_EQ(c.counts_per_nm, 1e6);  // 1000 counts per N*mm is 1e6 per N*m
  const BoxCalibration imperial = ParseBoxConfiguration(Page("4448.2216152605", "112.9848290276167", "lbf", "lbf-in"));
  EXPECT_NEAR(imperial.counts_per_n, 1000.0, 1e-9);
  EXPECT_NEAR(imperial.counts_per_nm, 1000.0, 1e-9);
}

TEST(NetFtBox, EveryUnitTheBoxHasIsKnown) {
  for (const char* u : {"N", "lbf", "klbf", "kN", "kgf", "gf"}) EXPECT_TRUE(NewtonsPer(u).has_value()) << u;
  for (const char* u : {"N-m", "N-mm", "lbf-in", "lbf-ft", "kN-m", "kgf-cm", "Nm", "Nmm", "kg-cm"}) {
    EXPECT_TRUE(NewtonMetresPer(u).has_value()) << u;
  }
  EXPECT_DOUBLE_EQ(*NewtonsPer("kgf"), 9.80665);
  EXPECT_DOUBLE_EQ(*NewtonMetresPer("lbf-ft"), 12 * *NewtonMetresPer("lbf-in"));
}

TEST(NetFtBox, ABadPageIsNamed) {
  ExpectBoxError("<netft><prodname>x</prodname></netft>", "<cfgcpf>");
  ExpectBoxError(Page("0"), "<cfgcpf> is '0'");
  ExpectBoxError(Page("-1"), "<cfgcpf>");
  ExpectBoxError(Page("1e6x"), "<cfgcpf>");
  ExpectBoxError(Page("1000000", "nan"), "<cfgcpt>");
  ExpectBoxError(Page("1000000", "1000", "stone"), "unknown force unit");
  ExpectBoxError(Page("1000000", "1000", "N", "furlong-lb"), "unknown torque unit");
  ExpectBoxError("<html>404 Not Found", "not XML");
  ExpectBoxError("<netft><prodname>x</prodname><prodname>y</prodname></netft>", "more than once");
}

TEST(NetFtBox, TheBoxIsTheSourceAndAnOverrideMustAgreeWithIt) {
  const BoxCalibration box = ParseBoxConfiguration(Page());
  const CountsPerUnit from_box = ResolveCalibration(box, "", std::nullopt, std::nullopt);
  EXPECT_EQ(from_box.force, 1e6);
  EXPECT_NE(from_box.source.find("Net F/T Mini45"), std::string::npos);
  EXPECT_EQ(ResolveCalibration(box, "", 1e6, 1e6).torque, 1e6);  // an override that agrees changes nothing
  try {
    ResolveCalibration(box, "", 1e6, 2e6);
    FAIL() << "a torque override the box contradicts was taken";
  } catch (const BoxError& e) {
    EXPECT_NE(std::string(e.what()).find("counts_per_torque = 2000000 in the config"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ResolveCalibration(box, "", 2e6, 1e6), BoxError);
}

TEST(NetFtBox, WithoutThePageOnlyAnOverrideWillDo) {
  const CountsPerUnit c = ResolveCalibration(std::nullopt, "connection refused", 5e5, 7e5);
  EXPECT_EQ(c.force, 5e5);
  EXPECT_EQ(c.torque, 7e5);
  EXPECT_NE(c.source.find("connection refused"), std::string::npos);
  try {
    ResolveCalibration(std::nullopt, "connection refused", std::nullopt, std::nullopt);
    FAIL() << "no calibration, and no error";
  } catch (const BoxError& e) {
    EXPECT_NE(std::string(e.what()).find("connection refused"), std::string::npos) << e.what();
  }
}

TEST(NetFtBox, NoBoxIsAnErrorAfterTheTimeout) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);  // a port nobody listens on: bound, then closed
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  double fake_now = 0;  // each reading of the clock is 0.1 s later: the timeout needs no wall time
  std::string error;
  const auto box = ReadBoxCalibration("127.0.0.1", ntohs(addr.sin_port), 0.5, [&] { return fake_now += 0.1; }, &error);
  EXPECT_FALSE(box.has_value());
  EXPECT_NE(error.find("netftapi2.xml"), std::string::npos) << error;
}

}  // namespace
}  // namespace ecs_bridge::netft
