// Times Debian's XNNPACK qs8 fully-connected operator (per-tensor weight scale: the only qs8
// weights that version has) on GEMM shapes, for scripts/compare_peers.sh. Not part of the
// project's build: the script compiles it against libxnnpack-dev.
//   xnnpack_fc --threads N --repeats R MxKxN...
// Prints one JSON object per shape: {"shape": "MxKxN", "threads": N, "ms": median, "gops": ...}.
#include <pthreadpool.h>
#include <xnnpack.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  int threads = 1, repeats = 5;
  std::vector<std::string> shapes;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc) repeats = std::atoi(argv[++i]);
    else shapes.push_back(argv[i]);
  }
  if (xnn_initialize(nullptr) != xnn_status_success) {
    std::fprintf(stderr, "xnnpack_fc: xnn_initialize failed\n");
    return 1;
  }
  pthreadpool_t pool = threads > 1 ? pthreadpool_create(threads) : nullptr;
  std::mt19937 g(1);
  std::uniform_int_distribution<int> d8(-127, 127);
  for (const std::string& s : shapes) {
    int m = 0, k = 0, n = 0;
    if (std::sscanf(s.c_str(), "%dx%dx%d", &m, &k, &n) != 3 || m <= 0 || k <= 0 || n <= 0) {
      std::fprintf(stderr, "xnnpack_fc: bad shape '%s' (want MxKxN)\n", s.c_str());
      return 1;
    }
    std::vector<int8_t> a(static_cast<size_t>(m) * k), w(static_cast<size_t>(n) * k),
        c(static_cast<size_t>(m) * n);
    std::vector<int32_t> bias(n, 0);
    for (int8_t& v : a) v = static_cast<int8_t>(d8(g));
    for (int8_t& v : w) v = static_cast<int8_t>(d8(g));
    xnn_operator_t op = nullptr;
    if (xnn_create_fully_connected_nc_qs8(k, n, k, n, 0, 0.05f, 0.01f, w.data(), bias.data(), 0,
                                          2.0f, -128, 127, 0, &op) != xnn_status_success ||
        xnn_setup_fully_connected_nc_qs8(op, m, a.data(), c.data(), pool) != xnn_status_success) {
      std::fprintf(stderr, "xnnpack_fc: cannot create the operator for %s\n", s.c_str());
      return 1;
    }
    xnn_run_operator(op, pool);  // warm-up
    std::vector<double> ms;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      xnn_run_operator(op, pool);
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(ms.begin(), ms.end());
    const double med = ms[ms.size() / 2];
    std::printf("{\"shape\": \"%s\", \"threads\": %d, \"ms\": %.4f, \"gops\": %.2f}\n", s.c_str(),
                threads, med, 2.0 * m * k * n / (med * 1e6));
    xnn_delete_operator(op);
  }
  if (pool) pthreadpool_destroy(pool);
  xnn_deinitialize();
  return 0;
}
