#include "transformer_schedule.h"

#include <initializer_list>
#include <random>
#include <utility>

namespace vedet::test {
namespace {

// Records ops in execution order: each op reads some buffers (extending their lifetimes to it),
// writes one new buffer and may use scratch that lives only during the op.
class ScheduleBuilder {
 public:
  explicit ScheduleBuilder(uint32_t alignment) : alignment_(alignment) {}

  size_t run(std::initializer_list<size_t> inputs, int64_t output_bytes,
             std::initializer_list<int64_t> scratch_bytes = {}) {
    for (size_t input : inputs) buffers_[input].last_op = op_;
    for (int64_t bytes : scratch_bytes) add(bytes);
    const size_t output = add(output_bytes);
    ++op_;
    return output;
  }

  std::vector<BufferRequest> take() { return std::move(buffers_); }

 private:
  size_t add(int64_t bytes) {
    buffers_.push_back({static_cast<uint64_t>(bytes), alignment_, op_, op_});
    return buffers_.size() - 1;
  }

  uint32_t alignment_;
  int32_t op_ = 0;
  std::vector<BufferRequest> buffers_;
};

}  // namespace

std::vector<BufferRequest> transformer_schedule(const DecoderShape& s) {
  ScheduleBuilder b(s.alignment);
  const int64_t M = s.queries, N = s.keys, C = s.embed, F = s.ffn;
  const int64_t int32 = 4;
  const int64_t query_act = M * C;             // one int8 query activation
  const int64_t key_act = N * C;               // one int8 key/value activation
  const int64_t norm_stats = M * 2 * int32;    // per-row mean and reciprocal std
  const int64_t key_row_tile_acc = N / 16 * C * int32;  // int32 accumulators of 1/16 of the rows

  // Decoder inputs, alive until their last reader in the last layer.
  const size_t memory = b.run({}, key_act);     // image tokens
  const size_t key_pos = b.run({}, key_act);    // their positional encoding
  const size_t query_pos = b.run({}, query_act);
  size_t x = b.run({}, query_act);              // initial queries: the residual stream
  std::vector<size_t> layer_outputs;

  for (int64_t layer = 0; layer < s.layers; ++layer) {
    // Self-attention over the queries, one head at a time: int32 scores and int8 probabilities.
    const size_t q = b.run({x, query_pos}, query_act);
    const size_t k = b.run({x, query_pos}, query_act);
    const size_t v = b.run({x}, query_act);
    const size_t attn = b.run({q, k, v}, query_act, {M * M * int32, M * M});
    const size_t proj = b.run({attn}, query_act, {M * C * int32});
    const size_t x1 = b.run({x, proj}, query_act);
    const size_t x1n = b.run({x1}, query_act, {norm_stats});

    // Cross-attention to the image tokens: per-layer K/V projections, scores tiled by queries.
    const size_t cq = b.run({x1n, query_pos}, query_act);
    const size_t ck = b.run({memory, key_pos}, key_act, {key_row_tile_acc});
    const size_t cv = b.run({memory}, key_act, {key_row_tile_acc});
    const size_t cattn =
        b.run({cq, ck, cv}, query_act, {s.query_tile * N * int32, s.query_tile * N});
    const size_t cproj = b.run({cattn}, query_act, {M * C * int32});
    const size_t x2 = b.run({x1n, cproj}, query_act);
    const size_t x2n = b.run({x2}, query_act, {norm_stats});

    // FFN: the 8x wide int8 hidden layer, int32 accumulators for the down projection.
    const size_t hidden = b.run({x2n}, M * F, {M * F * int32 / 8});
    const size_t down = b.run({hidden}, query_act, {M * C * int32});
    const size_t x3 = b.run({x2n, down}, query_act);
    x = b.run({x3}, query_act, {norm_stats});
    if (s.heads_on_every_layer) layer_outputs.push_back(x);
  }
  if (!s.heads_on_every_layer) layer_outputs.push_back(x);

  // Heads: class logits and box code, int32 before dequantisation.
  for (size_t out : layer_outputs) {
    const size_t cls_hidden = b.run({out}, query_act);
    b.run({cls_hidden}, M * s.classes * int32);
    const size_t reg_hidden = b.run({out}, query_act);
    b.run({reg_hidden}, M * 10 * int32);
  }
  return b.take();
}

std::vector<DecoderShape> decoder_shapes() {
  std::vector<DecoderShape> shapes;
  DecoderShape released;
  released.name = "released (900 q, 48000 k, 6 layers)";
  shapes.push_back(released);

  DecoderShape two_frames = released;
  two_frames.name = "two frames (900 q, 96000 k)";
  two_frames.keys = 96000;
  shapes.push_back(two_frames);

  DecoderShape wide_tile = released;
  wide_tile.name = "query tile 128";
  wide_tile.query_tile = 128;
  shapes.push_back(wide_tile);

  DecoderShape r50;
  r50.name = "small (600 q, 6x20x50 k, C 256)";
  r50.queries = 600;
  r50.keys = 6 * 20 * 50;
  shapes.push_back(r50);

  DecoderShape tiny;
  tiny.name = "tiny (100 q, 1000 k, C 64, 2 layers)";
  tiny.queries = 100;
  tiny.keys = 1000;
  tiny.embed = 64;
  tiny.ffn = 256;
  tiny.layers = 2;
  tiny.query_tile = 16;
  shapes.push_back(tiny);

  DecoderShape one_layer = released;
  one_layer.name = "one layer, alignment 16";
  one_layer.layers = 1;
  one_layer.alignment = 16;
  shapes.push_back(one_layer);

  DecoderShape all_heads = released;
  all_heads.name = "heads on every layer";
  all_heads.heads_on_every_layer = true;
  shapes.push_back(all_heads);
  return shapes;
}

DecoderShape random_decoder_shape(uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto pick = [&rng](std::initializer_list<int64_t> choices) {
    std::uniform_int_distribution<size_t> index(0, choices.size() - 1);
    return *(choices.begin() + index(rng));
  };
  DecoderShape s;
  s.name = "random shape, seed " + std::to_string(seed);
  s.queries = std::uniform_int_distribution<int64_t>(100, 1500)(rng);
  s.keys = pick({1, 2}) * pick({6, 5}) * std::uniform_int_distribution<int64_t>(100, 8000)(rng);
  s.embed = pick({64, 128, 256, 384});
  s.ffn = s.embed * pick({2, 4, 8});
  s.layers = std::uniform_int_distribution<int64_t>(1, 8)(rng);
  s.query_tile = pick({8, 16, 32, 64, 128});
  s.alignment = static_cast<uint32_t>(pick({16, 32, 64, 128}));
  s.heads_on_every_layer = pick({0, 1}) == 1;
  return s;
}

}  // namespace vedet::test
