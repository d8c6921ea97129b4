// The checkpoint readers against fixtures torch wrote: every tensor must match what torch
// itself gives (values and shapes from the manifest), and every damaged or hostile file must
// be refused with one line naming the file.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <set>

#include "fixtures.h"
#include "vedet/host/checkpoint.h"

namespace vedet {
namespace {

using test::fixture_path;
using test::manifest;

std::vector<float> expected_values(const std::string& raw_file) {
  const std::vector<uint8_t> bytes = test::read_file(fixture_path(raw_file));
  std::vector<float> values(bytes.size() / sizeof(float));
  if (!values.empty()) std::memcpy(values.data(), bytes.data(), values.size() * sizeof(float));  // little-endian
  return values;
}

// Same float32 value, with NaN equal to NaN and -0 distinct from +0.
bool same_float(float a, float b) {
  if (std::isnan(a) || std::isnan(b)) return std::isnan(a) && std::isnan(b);
  return a == b && std::signbit(a) == std::signbit(b);
}

void expect_matches_torch(const std::string& file, const TensorMap& tensors) {
  const nlohmann::json& expected = manifest()["readable"][file];
  ASSERT_TRUE(expected.is_object()) << file << " is not in the manifest";

  std::set<std::string> expected_keys;
  std::set<std::string> keys;
  for (const auto& item : expected.items()) expected_keys.insert(item.key());
  for (const auto& item : tensors) keys.insert(item.first);
  EXPECT_EQ(keys, expected_keys);

  for (const auto& item : expected.items()) {
    const auto found = tensors.find(item.key());
    if (found == tensors.end()) continue;  // reported by the key comparison
    const HostTensor& tensor = found->second;
    const auto shape = item.value()["shape"].get<std::vector<int64_t>>();
    EXPECT_EQ(tensor.shape, shape) << item.key();
    const std::vector<float> values = expected_values(item.value()["values"].get<std::string>());
    ASSERT_EQ(tensor.data.size(), values.size()) << item.key();
    EXPECT_EQ(tensor.numel(), static_cast<int64_t>(values.size())) << item.key();
    for (size_t i = 0; i < values.size(); ++i) {
      if (!same_float(tensor.data[i], values[i])) {
        ADD_FAILURE() << item.key() << "[" << i << "] is " << tensor.data[i] << ", torch says " << values[i];
        break;
      }
    }
  }
}

TEST(CheckpointFixtures, ManifestIsPresent) {
  ASSERT_TRUE(manifest().is_object() && manifest().contains("readable"))
      << "missing or invalid " << fixture_path("manifest.json") << "; build the vedet_checkpoint_fixtures target";
  EXPECT_GE(test::fixture_names("readable").size(), 10u);
  EXPECT_GE(test::fixture_names("refusals").size(), 40u);
}

// ---- every readable fixture, through read_checkpoint ----

class ReadableCheckpoint : public ::testing::TestWithParam<std::string> {};

TEST_P(ReadableCheckpoint, MatchesTorch) {
  expect_matches_torch(GetParam(), read_checkpoint(fixture_path(GetParam())));
}

INSTANTIATE_TEST_SUITE_P(Fixtures, ReadableCheckpoint, ::testing::ValuesIn(test::fixture_names("readable")),
                         [](const auto& param_info) { return test::test_name(param_info.param); });
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(ReadableCheckpoint);

// ---- specific properties, spelled out ----

TEST(TorchZipCheckpoint, MmcvCheckpointYieldsOnlyTheStateDict) {
  const TensorMap tensors = read_torch_zip(fixture_path("mmcv.pth"));
  EXPECT_EQ(tensors.count("meta"), 0u);
  EXPECT_EQ(tensors.count("optimizer"), 0u);
  EXPECT_EQ(tensors.count("pts_bbox_head.query_points"), 1u);
  expect_matches_torch("mmcv.pth", tensors);
}

TEST(TorchZipCheckpoint, OneTensorUnderTwoKeysGivesTwoEqualCopies) {
  const TensorMap tensors = read_checkpoint(fixture_path("mmcv.pth"));
  ASSERT_EQ(tensors.count("head.embed.weight"), 1u);
  ASSERT_EQ(tensors.count("head.proj.weight"), 1u);
  EXPECT_EQ(tensors.at("head.embed.weight").data, tensors.at("head.proj.weight").data);
  EXPECT_EQ(tensors.at("head.embed.weight").shape, (std::vector<int64_t>{2, 3}));
}

TEST(TorchZipCheckpoint, ScalarHasEmptyShapeAndOneValue) {
  const TensorMap tensors = read_checkpoint(fixture_path("mmcv.pth"));
  const HostTensor& scalar = tensors.at("scalar");
  EXPECT_TRUE(scalar.shape.empty());
  ASSERT_EQ(scalar.data.size(), 1u);
  EXPECT_EQ(scalar.data[0], 2.5f);
}

TEST(TorchZipCheckpoint, TransposedViewIsReturnedInCOrder) {
  const TensorMap tensors = read_checkpoint(fixture_path("mmcv.pth"));
  EXPECT_EQ(tensors.at("transposed").shape, (std::vector<int64_t>{5, 3}));
  expect_matches_torch("mmcv.pth", tensors);
}

TEST(TorchZipCheckpoint, BareStateDictSkipsNonTensorEntries) {
  const TensorMap tensors = read_checkpoint(fixture_path("bare.pth"));
  EXPECT_EQ(tensors.count("not_a_tensor"), 0u);
  EXPECT_EQ(tensors.count("a_string"), 0u);
  ASSERT_EQ(tensors.count("1.num_batches_tracked"), 1u);
  EXPECT_EQ(tensors.at("1.num_batches_tracked").data, std::vector<float>{1.0f});
}

TEST(SafetensorsCheckpoint, ReadDirectly) {
  expect_matches_torch("fp32.safetensors", read_safetensors(fixture_path("fp32.safetensors")));
  expect_matches_torch("fp16.safetensors", read_safetensors(fixture_path("fp16.safetensors")));
}

TEST(CheckpointFormat, ReadersRefuseTheOtherFormat) {
  EXPECT_THROW(read_safetensors(fixture_path("mmcv.pth")), Error);
  EXPECT_THROW(read_torch_zip(fixture_path("fp32.safetensors")), Error);
}

TEST(CheckpointFormat, MissingFileAndDirectoryAreRefused) {
  for (const std::string& path : {fixture_path("no_such_file.pth"), std::string(VEDET_CHECKPOINT_FIXTURES)}) {
    try {
      read_checkpoint(path);
      ADD_FAILURE() << path << " was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind(path + ": ", 0), 0u) << e.what();
    }
  }
}

// ---- every refusal fixture: vedet::Error, one line, starting with the path ----

class RefusedCheckpoint : public ::testing::TestWithParam<std::string> {};

TEST_P(RefusedCheckpoint, ThrowsOneLineErrorNamingTheFile) {
  const std::string path = fixture_path(GetParam());
  const std::string part = manifest()["refusals"][GetParam()].get<std::string>();
  try {
    const TensorMap tensors = read_checkpoint(path);
    ADD_FAILURE() << path << " was accepted with " << tensors.size() << " tensors";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.rfind(path + ": ", 0), 0u) << message;
    EXPECT_EQ(message.find_first_of("\n\r"), std::string::npos) << message;
    EXPECT_NE(message.find(part), std::string::npos) << "message:  " << message << "\nexpected: ..." << part << "...";
  }
}

INSTANTIATE_TEST_SUITE_P(Fixtures, RefusedCheckpoint, ::testing::ValuesIn(test::fixture_names("refusals")),
                         [](const auto& param_info) { return test::test_name(param_info.param); });
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(RefusedCheckpoint);

}  // namespace
}  // namespace vedet
