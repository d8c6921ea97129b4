// The model container: a file built with the generated writer verifies, keeps its constant
// tensors 64-byte aligned for in-place use, and damaged files are refused by the Verifier
// without crashing (the runtime's loader adds semantic checks on top).
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <new>
#include <random>
#include <vector>

#include "vedet/schema/vedet_generated.h"

namespace {

std::vector<uint8_t> build_model(size_t tensor_bytes) {
  flatbuffers::FlatBufferBuilder b;
  auto cfg = vedet::fb::CreateModelConfigDirect(b, "tiny", 32, 2, 4, 64, 40);
  std::vector<uint8_t> payload(tensor_bytes);
  for (size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<uint8_t>(i * 7 + 1);
  b.ForceVectorAlignment(payload.size(), sizeof(uint8_t), 64);
  auto data = b.CreateVector(payload);
  std::vector<int64_t> shape = {static_cast<int64_t>(tensor_bytes)};
  auto tensor = vedet::fb::CreateTensor(b, b.CreateString("w"), vedet::fb::DType::Int8,
                                        b.CreateVector(shape), 0, data);
  std::vector<flatbuffers::Offset<vedet::fb::Tensor>> tensors = {tensor};
  auto model = vedet::fb::CreateModel(b, 1, b.CreateString("test"), cfg, 0, b.CreateVector(tensors));
  vedet::fb::FinishModelBuffer(b, model);
  return std::vector<uint8_t>(b.GetBufferPointer(), b.GetBufferPointer() + b.GetSize());
}

// The file as a loader sees it: copied to a 64-byte aligned address (mmap gives page alignment).
struct AlignedCopy {
  uint8_t* p;
  size_t n;
  explicit AlignedCopy(const std::vector<uint8_t>& v)
      : p(static_cast<uint8_t*>(::operator new(v.size() + 1, std::align_val_t(64)))), n(v.size()) {
    if (!v.empty()) std::memcpy(p, v.data(), v.size());
  }
  ~AlignedCopy() { ::operator delete(p, std::align_val_t(64)); }
  bool verifies() const {
    flatbuffers::Verifier v(p, n);
    return vedet::fb::VerifyModelBuffer(v);
  }
};

TEST(Schema, BuiltModelVerifiesAndTensorsAre64ByteAligned) {
  for (size_t bytes : {1u, 63u, 64u, 65u, 1000u}) {
    const AlignedCopy f(build_model(bytes));
    ASSERT_TRUE(vedet::fb::ModelBufferHasIdentifier(f.p));
    ASSERT_TRUE(f.verifies());
    const vedet::fb::Model* m = vedet::fb::GetModel(f.p);
    EXPECT_EQ(m->schema_version(), 1u);
    EXPECT_EQ(m->config()->embed_dims(), 32);
    const auto* data = m->tensors()->Get(0)->data();
    ASSERT_EQ(data->size(), bytes);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(data->data()) % 64, 0u) << bytes << " bytes";
    EXPECT_EQ(data->Get(bytes - 1), static_cast<uint8_t>((bytes - 1) * 7 + 1));
  }
}

TEST(Schema, WrongIdentifierAndTruncationAreRefused) {
  std::vector<uint8_t> file = build_model(256);
  std::vector<uint8_t> bad_id = file;
  std::memcpy(bad_id.data() + 4, "XXXX", 4);
  const AlignedCopy a(bad_id);
  EXPECT_FALSE(vedet::fb::ModelBufferHasIdentifier(a.p));
  EXPECT_FALSE(a.verifies());
  // (The last bytes of a flatbuffer can be alignment padding that nothing references, so a cut
  // there is invisible to the Verifier; the loader's semantic checks cover the file size.)
  for (size_t cut : {size_t(0), size_t(4), size_t(8), file.size() / 4, file.size() / 2,
                     3 * file.size() / 4}) {
    std::vector<uint8_t> t(file.begin(), file.begin() + static_cast<long>(cut));
    const AlignedCopy c(t);
    EXPECT_FALSE(c.verifies()) << "cut at " << cut;
  }
}

TEST(Schema, RandomDamageNeverCrashesTheVerifier) {
  const std::vector<uint8_t> file = build_model(128);
  std::mt19937 g(11);
  int refused = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<uint8_t> d = file;
    const int flips = 1 + static_cast<int>(g() % 4);
    for (int i = 0; i < flips; ++i) d[g() % d.size()] ^= static_cast<uint8_t>(1 + g() % 255);
    const AlignedCopy c(d);
    if (!c.verifies()) ++refused;  // accepted ones are structurally valid flatbuffers
  }
  EXPECT_GT(refused, 0);
}

}  // namespace
