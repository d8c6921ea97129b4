// The int8 decoder's own schedule (int8::decoder_buffers) planned for the shipped
// configurations and rigs: no two live buffers overlap (verify_arena_plan and a direct pairwise
// check), and the arena is within 10% of its lower bound.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include "vedet/int8/layout.h"
#include "vedet/plan.h"

namespace vedet {
namespace {

ModelConfig config(int C, int L, int heads, int ffn, int M, int bands, int frames,
                   std::vector<int> pe, std::vector<int> reg, int classes) {
  ModelConfig c;
  c.embed_dims = C;
  c.num_layers = L;
  c.num_heads = heads;
  c.ffn_dims = ffn;
  c.num_query = M;
  c.fourier_bands = bands;
  c.frames = frames;
  c.pe_hidden_dims = pe;
  c.reg_hidden_dims = reg;
  c.classes.assign(classes, "c");
  return c;
}

struct Case {
  const char* name;
  ModelConfig cfg;
  int cameras, feat_h, feat_w, valid;
};

TEST(DecoderPlan, NoOverlapAndWithinTenPercentOfTheLowerBound) {
  const std::vector<Case> cases = {
      {"released 2-frame 1600x640", config(256, 6, 8, 2048, 900, 64, 2, {1920}, {512, 512}, 10), 6, 40, 100, 4000},
      {"R50 1056x384", config(256, 6, 8, 2048, 900, 64, 1, {1920}, {512, 512}, 10), 6, 24, 66, 1584},
      {"tiny padded", config(32, 2, 4, 64, 40, 4, 2, {48}, {32}, 10), 6, 8, 20, 160},
  };
  for (const Case& c : cases)
    for (int qk_bits : {8, 13}) {
      ImageLayout l;
      l.feat_h = c.feat_h;
      l.feat_w = c.feat_w;
      const int8::DecoderDims d = int8::decoder_dims(c.cfg, c.cameras, l, c.valid, qk_bits);
      const std::vector<int8::BufferSpec> specs = int8::decoder_buffers(d);
      std::vector<BufferRequest> req;
      for (const auto& s : specs) req.push_back({s.size, s.alignment, s.first_op, s.last_op});
      const ArenaPlan plan = plan_arena(req);
      SCOPED_TRACE(std::string(c.name) + " qk_bits " + std::to_string(qk_bits));
      EXPECT_EQ(verify_arena_plan(req.data(), plan.offsets.data(), req.size(), plan.arena_size),
                nullptr);
      for (size_t i = 0; i < req.size(); ++i)
        for (size_t j = i + 1; j < req.size(); ++j) {
          const bool live = req[i].first_op <= req[j].last_op && req[j].first_op <= req[i].last_op;
          const uint64_t ei = plan.offsets[i] + align_up(req[i].size, req[i].alignment);
          const uint64_t ej = plan.offsets[j] + align_up(req[j].size, req[j].alignment);
          const bool disjoint = req[i].size == 0 || req[j].size == 0 || ei <= plan.offsets[j] ||
                                ej <= plan.offsets[i];
          EXPECT_TRUE(!live || disjoint) << specs[i].name << " and " << specs[j].name;
        }
      EXPECT_GT(plan.lower_bound, 0u);
      EXPECT_LE(static_cast<double>(plan.arena_size), 1.10 * static_cast<double>(plan.lower_bound));
      std::printf("measured: %s qk_bits %d: arena %.2f MiB, lower bound %.2f MiB, ratio %.4f\n",
                  c.name, qk_bits, plan.arena_size / 1048576.0, plan.lower_bound / 1048576.0,
                  static_cast<double>(plan.arena_size) / plan.lower_bound);
    }
}

}  // namespace
}  // namespace vedet
