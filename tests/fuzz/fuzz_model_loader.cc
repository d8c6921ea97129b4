// libFuzzer target for Model::load (built with clang -fsanitize=fuzzer,address,undefined by
// tests/int8/CMakeLists.txt): the input is copied to a 64-byte aligned block of exactly its
// size (so that AddressSanitizer sees any read past the end) and loaded; a model that loads
// must give a sane Session::required_arena_bytes.
//
// With VEDET_FUZZ_SWEEP=MODEL.vdet in the environment the binary instead runs a fixed sweep
// over that model under the sanitizers and exits: every truncation near the start and the end
// and a strided sample of the others; every byte that is not tensor payload (the flatbuffer's
// structure, shapes, names, configuration, rig, memory plan, activations) and a strided sample
// of the payload, with bit flips.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "vedet/int8/model.h"
#include "vedet/int8/session.h"
#include "vedet/schema/vedet_generated.h"

namespace {

// A 64-byte aligned copy of exactly `size` bytes.
struct Copy {
  Copy(const uint8_t* data, size_t size) {
    if (posix_memalign(&p, 64, size ? size : 1) != 0) std::abort();
    if (size) std::memcpy(p, data, size);
  }
  ~Copy() { std::free(p); }
  Copy(const Copy&) = delete;
  Copy& operator=(const Copy&) = delete;
  void* p = nullptr;
};

// 0 refused, 1 loaded. Aborts on a broken contract.
int load_once(const uint8_t* data, size_t size) {
  Copy c(data, size);
  vedet::int8::Model m;
  std::string err;
  if (!m.load(c.p, size, &err)) {
    if (err.empty() || err.find('\n') != std::string::npos) {
      std::fprintf(stderr, "load failed without a one-line message: \"%s\"\n", err.c_str());
      std::abort();
    }
    return 0;
  }
  const uint64_t need = vedet::int8::Session::required_arena_bytes(m, 2);
  if (need < m.arena_size() || need > (uint64_t(1) << 41)) {
    std::fprintf(stderr, "loaded with required_arena_bytes %llu\n",
                 static_cast<unsigned long long>(need));
    std::abort();
  }
  return 1;
}

std::vector<uint8_t> read_all(const char* path) {
  std::vector<uint8_t> b;
  if (FILE* f = std::fopen(path, "rb")) {
    uint8_t tmp[65536];
    size_t n;
    while ((n = std::fread(tmp, 1, sizeof tmp, f)) > 0) b.insert(b.end(), tmp, tmp + n);
    std::fclose(f);
  }
  return b;
}

// Loads in place (`p` is 64-byte aligned). 0 refused, 1 loaded; aborts on a broken contract.
int load_in_place(const uint8_t* p, size_t size) {
  vedet::int8::Model m;
  std::string err;
  if (!m.load(p, size, &err)) {
    if (err.empty() || err.find('\n') != std::string::npos) std::abort();
    return 0;
  }
  const uint64_t need = vedet::int8::Session::required_arena_bytes(m, 2);
  if (need < m.arena_size() || need > (uint64_t(1) << 41)) std::abort();
  return 1;
}

void sweep(const char* path) {
  const std::vector<uint8_t> file = read_all(path);
  if (file.empty()) {
    std::fprintf(stderr, "sweep: cannot read %s\n", path);
    std::exit(1);
  }
  const size_t n = file.size();
  Copy c(file.data(), n);
  uint8_t* b = static_cast<uint8_t*>(c.p);
  long loads = 0, loaded = 0;
  if (load_in_place(b, n) != 1) {
    std::fprintf(stderr, "sweep: %s does not load\n", path);
    std::exit(1);
  }
  // Truncations, each in a block of exactly its size. The file ends in alignment padding:
  // cutting only zeros off the end may load.
  size_t padding = 0;
  while (padding < n && file[n - 1 - padding] == 0) ++padding;
  for (size_t l = 0; l < n; ++l) {
    if (l >= 512 && l + 512 < n && l % 997 != 0) continue;
    if (load_once(file.data(), l) && l < n - padding) {
      std::fprintf(stderr, "sweep: the model truncated to %zu of %zu bytes loads\n", l, n);
      std::exit(1);
    }
    ++loads;
  }
  // Tensor payload: most of the file, and only some of it is range-checked. The tensors come
  // after everything else (the root table, configuration, rig, memory plan, activations).
  std::vector<bool> payload(n, false);
  size_t tensors_begin = n;
  for (const vedet::fb::Tensor* t : *vedet::fb::GetModel(b)->tensors()) {
    const auto at = static_cast<size_t>(reinterpret_cast<const uint8_t*>(t) - b);
    tensors_begin = std::min(tensors_begin, at);
    if (t->data())
      for (size_t i = 0; i < t->data()->size(); ++i)
        payload[static_cast<size_t>(t->data()->data() + i - b)] = true;
  }
  // Three bit flips (small, large positive and sign changes of whatever value the byte is part
  // of): all three for every byte before the tensors, one of them (in turn) for every byte of
  // the tensors' tables, vtables, names and shapes, all three for a strided sample of payload.
  const uint8_t flips[3] = {0x01, 0x40, 0x80};
  long positions = 0;
  // VEDET_FUZZ_SWEEP_EVERY=K: only every K-th byte outside the payload (a large model in the
  // test command's time).
  const char* every_env = std::getenv("VEDET_FUZZ_SWEEP_EVERY");
  const size_t every = every_env && std::atoi(every_env) > 1 ? static_cast<size_t>(std::atoi(every_env)) : 1;
  for (size_t i = 0; i < n; ++i) {
    if (payload[i] && i % 499 != 0) continue;
    if (!payload[i] && i % every != 0) continue;
    ++positions;
    const uint8_t o = b[i];
    for (int k = 0; k < 3; ++k) {
      if (i >= tensors_begin && !payload[i] && k != static_cast<int>(i % 3)) continue;
      b[i] = static_cast<uint8_t>(o ^ flips[k]);
      loaded += load_in_place(b, n);
      ++loads;
    }
    b[i] = o;
  }
  std::printf("sweep: %ld loads under the sanitizers (%ld byte positions changed), %ld of the "
              "corrupted models loaded\n", loads, positions, loaded);
  std::exit(0);
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (const char* p = std::getenv("VEDET_FUZZ_SWEEP")) sweep(p);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  load_once(data, size);
  return 0;
}
