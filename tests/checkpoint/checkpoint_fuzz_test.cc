// Robustness without libFuzzer: valid checkpoints, damaged at a few hundred deterministic
// pseudo-random places, must each be read or refused with vedet::Error; never anything else.
#include <gtest/gtest.h>
#include <zip.h>

#include <cstdio>
#include <random>
#include <utility>

#include "fixtures.h"
#include "vedet/host/checkpoint.h"

namespace vedet {
namespace {

using Bytes = std::vector<uint8_t>;
using Entries = std::vector<std::pair<std::string, Bytes>>;

// std::mt19937's sequence is fixed by the standard, so every run damages the same bytes.
class Damage {
 public:
  explicit Damage(uint32_t seed) : random_(seed) {}

  size_t below(size_t n) { return n == 0 ? 0 : random_() % n; }

  // One change at a position in [begin, end): flip bits, write an extreme value, cut the
  // data short, or insert a byte.
  void apply(Bytes& data, size_t begin, size_t end) {
    if (data.empty() || begin >= end) return;
    const size_t at = begin + below(end - begin);
    switch (below(4)) {
      case 0:
        data[at] ^= static_cast<uint8_t>(1 + below(255));
        break;
      case 1: {
        static const uint8_t kExtremes[] = {0x00, 0xff, 0x7f, 0x80};
        const uint8_t value = kExtremes[below(4)];
        for (size_t i = at, n = 1 + below(8); i < data.size() && n > 0; ++i, --n) data[i] = value;
        break;
      }
      case 2:
        data.resize(at);
        break;
      default:
        data.insert(data.begin() + static_cast<std::ptrdiff_t>(at), static_cast<uint8_t>(random_()));
        break;
    }
  }

 private:
  std::mt19937 random_;
};

struct Outcome {
  int read = 0;
  int refused = 0;
};

// Reads `path`; anything but success or a one-line vedet::Error naming the file fails the test.
void read_or_refuse(const std::string& path, const std::string& what, Outcome& outcome) {
  try {
    read_checkpoint(path);
    ++outcome.read;
  } catch (const Error& e) {
    ++outcome.refused;
    const std::string message = e.what();
    EXPECT_EQ(message.rfind(path + ": ", 0), 0u) << what << ": " << message;
    EXPECT_EQ(message.find_first_of("\n\r"), std::string::npos) << what << ": " << message;
  } catch (const std::exception& e) {
    ADD_FAILURE() << what << ": threw something other than vedet::Error: " << e.what();
  } catch (...) {
    ADD_FAILURE() << what << ": threw a non-std exception";
  }
}

std::string scratch_path(const std::string& name) { return ::testing::TempDir() + "vedet_fuzz_" + name; }

Entries read_zip_entries(const std::string& path) {
  int error = 0;
  zip_t* archive = zip_open(path.c_str(), ZIP_RDONLY, &error);
  if (archive == nullptr) throw std::runtime_error("cannot open " + path);
  Entries entries;
  for (zip_int64_t i = 0, n = zip_get_num_entries(archive, 0); i < n; ++i) {
    const auto index = static_cast<zip_uint64_t>(i);
    zip_stat_t stat;
    zip_stat_index(archive, index, 0, &stat);
    Bytes data(static_cast<size_t>(stat.size));
    zip_file_t* file = zip_fopen_index(archive, index, 0);
    if (file == nullptr || zip_fread(file, data.data(), data.size()) != static_cast<zip_int64_t>(data.size())) {
      throw std::runtime_error("cannot read " + path);
    }
    zip_fclose(file);
    entries.emplace_back(zip_get_name(archive, index, ZIP_FL_ENC_RAW), std::move(data));
  }
  zip_discard(archive);
  return entries;
}

// A well-formed zip (right CRCs and offsets) of the given entries, stored like torch does.
void write_zip(const std::string& path, const Entries& entries) {
  std::remove(path.c_str());
  int error = 0;
  zip_t* archive = zip_open(path.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &error);
  if (archive == nullptr) throw std::runtime_error("cannot create " + path);
  for (const auto& [name, data] : entries) {
    zip_source_t* source = zip_source_buffer(archive, data.data(), data.size(), 0);
    const zip_int64_t index = zip_file_add(archive, name.c_str(), source, ZIP_FL_ENC_UTF_8);
    if (index < 0) throw std::runtime_error("cannot add " + name);
    zip_set_file_compression(archive, static_cast<zip_uint64_t>(index), ZIP_CM_STORE, 0);
  }
  if (zip_close(archive) != 0) throw std::runtime_error("cannot write " + path);
}

// Raw damage anywhere in a small torch.save file: mostly caught by the zip layer (structure, CRC).
TEST(CheckpointFuzz, DamagedPthFile) {
  const Bytes original = test::read_file(test::fixture_path("bare.pth"));
  const std::string path = scratch_path("damaged.pth");
  Damage damage(20240601);
  Outcome outcome;
  for (int round = 0; round < 300; ++round) {
    Bytes data = original;
    damage.apply(data, 0, data.size());
    test::write_file(path, data);
    read_or_refuse(path, "round " + std::to_string(round), outcome);
  }
  std::remove(path.c_str());
  EXPECT_GT(outcome.refused, 0);
}

// Damage inside data.pkl (and storage records cut short), re-zipped with valid CRCs so the
// damage reaches the pickle machine and the tensor checks instead of stopping at the zip layer.
TEST(CheckpointFuzz, DamagedPickleInValidZip) {
  const Entries original = read_zip_entries(test::fixture_path("mmcv.pth"));
  size_t pickle = original.size();
  std::vector<size_t> records;
  for (size_t i = 0; i < original.size(); ++i) {
    const std::string& name = original[i].first;
    if (name.size() > 9 && name.compare(name.size() - 9, 9, "/data.pkl") == 0) pickle = i;
    if (name.find("/data/") != std::string::npos) records.push_back(i);
  }
  ASSERT_LT(pickle, original.size());
  ASSERT_FALSE(records.empty());

  const std::string path = scratch_path("damaged_pickle.pth");
  Damage damage(7);
  Outcome outcome;
  for (int round = 0; round < 400; ++round) {
    Entries entries = original;
    if (round % 8 == 7) {
      Bytes& record = entries[records[damage.below(records.size())]].second;
      record.resize(damage.below(record.size() + 1));
    } else {
      for (size_t n = 1 + damage.below(3); n > 0; --n) {
        Bytes& data = entries[pickle].second;
        damage.apply(data, 0, data.size());
      }
    }
    write_zip(path, entries);
    read_or_refuse(path, "round " + std::to_string(round), outcome);
  }
  std::remove(path.c_str());
  EXPECT_GT(outcome.refused, 0);
  EXPECT_GT(outcome.read, 0);  // some damage is harmless (e.g. in the metadata's strings)
}

// safetensors: damage mostly in the length field and the JSON header, some in the data.
TEST(CheckpointFuzz, DamagedSafetensorsFile) {
  for (const char* name : {"fp16.safetensors", "mixed.safetensors"}) {
    const Bytes original = test::read_file(test::fixture_path(name));
    ASSERT_GT(original.size(), 8u);
    uint64_t header_size = 0;
    for (int i = 0; i < 8; ++i) header_size |= uint64_t{original[i]} << (8 * i);
    const size_t header_end = static_cast<size_t>(8 + header_size);
    ASSERT_LE(header_end, original.size());

    const std::string path = scratch_path(std::string("damaged_") + name);
    Damage damage(99);
    Outcome outcome;
    for (int round = 0; round < 200; ++round) {
      Bytes data = original;
      if (round % 3 == 2) {
        damage.apply(data, 0, data.size());
      } else {
        damage.apply(data, 0, header_end);
      }
      test::write_file(path, data);
      read_or_refuse(path, std::string(name) + " round " + std::to_string(round), outcome);
    }
    std::remove(path.c_str());
    EXPECT_GT(outcome.refused, 0) << name;
  }
}

}  // namespace
}  // namespace vedet
