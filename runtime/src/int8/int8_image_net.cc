// Int8ImageNet: the runner with its own parameters, threads and memory.
#include "image_net_int8.h"

#include "vedet/aligned.h"
#include "vedet/error.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace int8 {

struct Int8ImageNet::Impl {
  ImageGraph g;
  ImageNetQuant q;
  ImageNetParams params;
  ThreadPool pool;
  AlignedVector<uint8_t> arena, scratch;
  ImageNetRunner runner;
  Observer* observer = nullptr;
  uint64_t arena_bytes = 0;
  Impl(ImageGraph graph, ImageNetQuant quant, int threads)
      : g(std::move(graph)), q(std::move(quant)), pool(threads) {}
};

Int8ImageNet::Int8ImageNet(ImageGraph graph, ImageNetQuant q, int input_h, int input_w,
                           const kernels::Int8Kernels& kernels, int threads)
    : impl_(new Impl(std::move(graph), std::move(q), threads)) {
  Impl& m = *impl_;
  if (const std::string e = image_net_quant_error(m.g, m.q); !e.empty())
    throw Error("int8 image network: " + e);
  if (input_h < 1 || input_w < 1 || input_h > m.g.tensors[0].h || input_w > m.g.tensors[0].w)
    throw Error("int8 image network: input larger than the graph's");
  m.params = image_net_params(m.q);
  const ImageNetRunner::Memory mem = ImageNetRunner::memory(m.g);
  if (!mem.error.empty()) throw Error("int8 image network: " + mem.error);
  m.arena.assign(mem.arena_bytes, 0);
  m.scratch.assign(mem.scratch_per_worker * m.pool.size(), 0);
  m.arena_bytes = mem.arena_bytes;
  m.runner.bind(&m.g, &m.params, input_h, input_w, &kernels, &m.pool, m.arena.data(),
                m.scratch.data(), mem.scratch_per_worker);
}

Int8ImageNet::~Int8ImageNet() = default;

uint64_t Int8ImageNet::arena_bytes() const { return impl_->arena_bytes; }
const ImageGraph& Int8ImageNet::graph() const { return impl_->g; }
void Int8ImageNet::set_observer(Observer* o) { impl_->observer = o; }

const int8_t* Int8ImageNet::tensor(int t, int* ld) const { return impl_->runner.tensor(t, ld); }

void Int8ImageNet::run_camera(const uint8_t* bgr, int64_t row_stride) {
  impl_->runner.run_camera(bgr, row_stride, impl_->observer);
}

void Int8ImageNet::output_float(float* chw) const {
  const Impl& m = *impl_;
  const int t = m.g.output;
  const ImageTensor& o = m.g.tensors[t];
  const ImageTensorQuant& qo = m.q.tensors[t];
  int ld = 0;
  const int8_t* src = m.runner.tensor(t, &ld);
  const size_t pixels = static_cast<size_t>(o.h) * o.w;
  for (size_t p = 0; p < pixels; ++p)
    for (int c = 0; c < o.c; ++c)
      chw[c * pixels + p] = static_cast<float>(qo.scale * (src[p * ld + c] - qo.zero_point));
}

}  // namespace int8
}  // namespace vedet
