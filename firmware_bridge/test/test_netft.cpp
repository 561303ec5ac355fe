// RDT encoding against bytes written out by hand from the ATI manual's layout, and sequence arithmetic.
#include <gtest/gtest.h>

#include <vector>

#include "ecs_bridge/netft.hpp"

namespace ecs_bridge::netft {
namespace {

TEST(Rdt, RequestBytes) {
  const auto start = EncodeRequest(kCmdStartRealtime, 0);
  EXPECT_EQ(std::vector<uint8_t>(start.begin(), start.end()),
            (std::vector<uint8_t>{0x12, 0x34, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00}));
  const auto bias = EncodeRequest(kCmdSetSoftwareBias, 0x01020304);
  EXPECT_EQ(std::vector<uint8_t>(bias.begin(), bias.end()),
            (std::vector<uint8_t>{0x12, 0x34, 0x00, 0x42, 0x01, 0x02, 0x03, 0x04}));
  const auto stop = EncodeRequest(kCmdStop, 0);
  EXPECT_EQ(stop[3], 0x00);
}

TEST(Rdt, RecordDecodesHandWrittenBytes) {
  // rdt_sequence 0x01020304, ft_sequence 5, status 0x80000000, Fx = 1,000,000, Fy = -1, Fz = 0x7FFFFFFF,
  // Tx = -2,000,000, Ty = 256, Tz = -256.
  const std::vector<uint8_t> bytes = {
      0x01, 0x02, 0x03, 0x04, 0x00, 0x00, 0x00, 0x05, 0x80, 0x00, 0x00, 0x00,
      0x00, 0x0F, 0x42, 0x40, 0xFF, 0xFF, 0xFF, 0xFF, 0x7F, 0xFF, 0xFF, 0xFF,
      0xFF, 0xE1, 0x7B, 0x80, 0x00, 0x00, 0x01, 0x00, 0xFF, 0xFF, 0xFF, 0x00};
  const auto record = DecodeRecord(bytes.data(), bytes.size());
  ASSERT_TRUE(record.has_value());
  EXPECT_EQ(record->rdt_sequence, 0x01020304u);
  EXPECT_EQ(record->ft_sequence, 5u);
  EXPECT_EQ(record->status, 0x80000000u);
  EXPECT_EQ(record->counts[0], 1000000);
  EXPECT_EQ(record->counts[1], -1);
  EXPECT_EQ(record->counts[2], 2147483647);
  EXPECT_EQ(record->counts[3], -2000000);
  EXPECT_EQ(record->counts[4], 256);
  EXPECT_EQ(record->counts[5], -256);
  const auto again = EncodeRecord(*record);
  EXPECT_EQ(std::vector<uint8_t>(again.begin(), again.end()), bytes);

  const Wrench w = ToWrench(*record, 1e6, 2e6);
  EXPECT_DOUBLE_EQ(w.force_n.x(), 1.0);
  EXPECT_DOUBLE_EQ(w.torque_nm.x(), -1.0);
}

TEST(Rdt, ShortOrLongPacketsAreRejected) {
  std::vector<uint8_t> bytes(kRecordSize, 0);
  EXPECT_FALSE(DecodeRecord(bytes.data(), kRecordSize - 1).has_value());
  EXPECT_FALSE(DecodeRecord(bytes.data(), 0).has_value());
  bytes.push_back(0);
  EXPECT_FALSE(DecodeRecord(bytes.data(), bytes.size()).has_value());
}

TEST(Rdt, SequenceGapsAreWrapAroundSafe) {
  EXPECT_EQ(LostBetween(10, 11), 0);
  EXPECT_EQ(LostBetween(10, 14), 3);
  EXPECT_EQ(LostBetween(0xFFFFFFFFu, 0u), 0);        // wrap, nothing lost
  EXPECT_EQ(LostBetween(0xFFFFFFFEu, 1u), 2);        // wrap with 0xFFFFFFFF and 0 lost
  EXPECT_EQ(LostBetween(10, 10), -1);                // duplicate
  EXPECT_EQ(LostBetween(10, 9), -1);                 // reordered
  EXPECT_EQ(LostBetween(0u, 0xFFFFFFFFu), -1);       // an old one from before the wrap
}

}  // namespace
}  // namespace ecs_bridge::netft
