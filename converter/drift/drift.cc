#include "vedet/host/drift.h"
#include "vedet/stage_names.h"

#include "vedet/int8/schedule.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <mutex>
#include <sstream>

#include "../io/json_util.h"

#include "int8/image_net_int8.h"
#include "kernels/int8_kernels.h"
#include "vedet/aligned.h"
#include "vedet/host/float_job.h"
#include "vedet/thread_pool.h"
#include "vedet/host/int8_job.h"

namespace vedet {

void DriftStats::add(double x, double y, double step) {
  const double e = x - y;
  sum_xx += x * x;
  sum_yy += y * y;
  sum_xy += x * y;
  sum_ee += e * e;
  max_abs = std::max(max_abs, std::fabs(e));
  if (step > 0) max_steps = std::max(max_steps, std::fabs(e) / step);
  ++count;
}

double DriftStats::cosine() const {
  if (sum_xx == 0 && sum_yy == 0) return 1.0;
  if (sum_xx == 0 || sum_yy == 0) return 0.0;
  return sum_xy / std::sqrt(sum_xx * sum_yy);
}

double DriftStats::sqnr_db() const {
  if (sum_ee == 0) return std::numeric_limits<double>::infinity();
  if (sum_xx == 0) return -std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(sum_xx / sum_ee);
}

DetectionDrift match_detections(const std::vector<Detection>& ref, const std::vector<Detection>& q,
                                double threshold, double max_distance) {
  DetectionDrift r;
  r.score_threshold = threshold;
  r.match_distance = max_distance;
  std::vector<const Detection*> a, b;
  for (const Detection& d : ref)
    if (d.score >= threshold) a.push_back(&d);
  for (const Detection& d : q)
    if (d.score >= threshold) b.push_back(&d);
  std::stable_sort(a.begin(), a.end(), [](const Detection* x, const Detection* y) { return x->score > y->score; });
  r.float_count = static_cast<int>(a.size());
  r.int8_count = static_cast<int>(b.size());
  std::vector<bool> used(b.size(), false);
  double sum_dist = 0, sum_score = 0;
  for (const Detection* d : a) {
    int best = -1;
    double best_dist = max_distance;
    for (size_t j = 0; j < b.size(); ++j) {
      if (used[j] || b[j]->label != d->label) continue;
      const double dist = std::hypot(b[j]->center[0] - d->center[0], b[j]->center[1] - d->center[1]);
      if (dist <= best_dist) {
        best_dist = dist;
        best = static_cast<int>(j);
      }
    }
    if (best < 0) continue;
    used[best] = true;
    ++r.matched;
    sum_dist += best_dist;
    r.max_center_distance = std::max(r.max_center_distance, best_dist);
    sum_score += std::fabs(b[best]->score - d->score);
  }
  if (r.matched) {
    r.mean_center_distance = sum_dist / r.matched;
    r.mean_score_difference = sum_score / r.matched;
  }
  return r;
}

namespace {

struct StoredStage {
  int bits = 8;
  std::vector<int8_t> d8;
  std::vector<int16_t> d16;
};

struct StageStore {
  std::map<std::string, StoredStage> stages;
};

std::string stage_name(int layer, const char* stage) {
  return layer < 0 ? std::string(stage) : "l" + std::to_string(layer) + "." + stage;
}

void store_stage(void* ctx, const int8::StageTensor& t) {
  StoredStage& s = static_cast<StageStore*>(ctx)->stages[stage_name(t.layer, t.stage)];
  s.bits = t.bits;
  if (t.bits == 16) {
    const int16_t* p = static_cast<const int16_t*>(t.data);
    s.d16.assign(p, p + t.count);
  } else {
    const int8_t* p = static_cast<const int8_t*>(t.data);
    s.d8.assign(p, p + t.count);
  }
}

// Compares the float path's calibration points with the stored int8 stages, chunk by chunk.
class StageComparer : public fp::TensorObserver {
 public:
  StageComparer(const StageStore& store, const int8::Model& model) : store_(store), model_(model) {}
  void observe(const std::string& name, const float* data, size_t n) override {
    if (name.rfind("pe.", 0) == 0) return;  // row blocks from worker threads, unordered
    std::lock_guard<std::mutex> lock(mu_);
    auto it = store_.stages.find(name);
    if (it == store_.stages.end()) return;
    const int8::ActQuant* q = model_.activation(name);
    if (!q) return;
    Entry& e = entries_[name];
    const StoredStage& s = it->second;
    const size_t total = s.bits == 16 ? s.d16.size() : s.d8.size();
    for (size_t i = 0; i < n && e.offset < total; ++i, ++e.offset) {
      const int v = s.bits == 16 ? s.d16[e.offset] : s.d8[e.offset];
      // Smoothed token-side stages are stored divided by s per channel: compared in float units,
      // with the channel's step.
      const double u = model_.stage_unsmooth(name, e.offset);
      e.stats.add(data[i], q->scale * (v - q->zero_point) * u, q->scale * u);
    }
  }
  // In the schedule's order: the stages before the layers, then each stage of a full layer
  // (the last: layer 0 lacks the self-attention) over every layer.
  std::vector<TensorDrift> results(const int8::DecoderDims& d) const {
    std::vector<TensorDrift> out;
    auto push = [&](const std::string& full, const std::string& shown, int layer) {
      auto it = entries_.find(full);
      if (it == entries_.end()) return;
      TensorDrift t;
      t.name = shown;
      t.layer = layer;
      t.has_steps = true;
      t.stats = it->second.stats;
      out.push_back(t);
    };
    std::vector<std::string> layer_stages;
    for (const int8::OpSpec& op : int8::decoder_schedule(d))
      for (const int8::StageSpec& st : op.stages) {
        if (op.layer < 0) push(st.name, st.name, -1);
        if (op.layer != d.L - 1) continue;
        if (std::find(layer_stages.begin(), layer_stages.end(), st.name) == layer_stages.end())
          layer_stages.push_back(st.name);
      }
    for (const std::string& st : layer_stages)
      for (int l = 0; l < d.L; ++l) push(stage_name(l, st.c_str()), st, l);
    return out;
  }

 private:
  struct Entry {
    size_t offset = 0;
    DriftStats stats;
  };
  const StageStore& store_;
  const int8::Model& model_;
  std::mutex mu_;
  std::map<std::string, Entry> entries_;
};

// The int8 image network's tensors of one camera, kept compact (pixels x channels).
struct ImageStore : int8::ImageNetRunner::Observer {
  std::vector<std::vector<int8_t>> t;
  void observe(int tensor, const int8_t* data, int64_t pixels, int c, int ld) override {
    std::vector<int8_t>& v = t[static_cast<size_t>(tensor)];
    v.resize(static_cast<size_t>(pixels) * c);
    for (int64_t p = 0; p < pixels; ++p) std::copy_n(data + p * ld, c, v.begin() + p * c);
  }
};

// The float image network's tensors of the same camera against them.
struct ImageCompare : fp::ImageObserver {
  const ImageStore* store = nullptr;
  const int8::ImageNetParams* q = nullptr;
  std::vector<DriftStats>* stats = nullptr;
  void observe(int tensor, const float* data, int64_t pixels, int c, int ld) override {
    const std::vector<int8_t>& v = store->t[static_cast<size_t>(tensor)];
    const int8::ImageTensorQuant& tq = q->tensors[static_cast<size_t>(tensor)];
    DriftStats& st = (*stats)[static_cast<size_t>(tensor)];
    for (int64_t p = 0; p < pixels; ++p)
      for (int ch = 0; ch < c; ++ch)
        st.add(data[p * ld + ch], tq.scale * (v[static_cast<size_t>(p) * c + ch] - tq.zero_point), tq.scale);
  }
};

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

DriftResult compute_drift(const DriftFiles& f, int threads, double score_threshold,
                          double match_distance) {
  DriftResult r;
  const bool from_images = !f.images.empty();
  Int8Job ij = from_images ? load_int8_model(f.model, threads)
                           : load_int8_job({f.model, f.features, f.prev_features, f.motion}, threads);
  if (from_images)
    set_int8_images(ij, f.images, f.prev_images, f.images_name, f.prev_images_name, f.motion);
  const int8::Model& m = *ij.model;
  r.cfg = m.config();
  const ModelConfig& cfg = r.cfg;

  // The float path with the checkpoint, for the rig the model was converted for.
  const ModelConfig fcfg = load_config(f.config);
  if (fcfg.embed_dims != cfg.embed_dims || fcfg.num_layers != cfg.num_layers ||
      fcfg.num_query != cfg.num_query || fcfg.frames != cfg.frames ||
      fcfg.num_classes() != cfg.num_classes())
    throw Error(f.config, "configuration differs from the one the model was converted with (" +
                              cfg.name + ")");
  const Rig frig = load_rig(f.rig);
  if (std::string e = validate_rig(frig, fcfg.feature_stride); !e.empty()) throw Error(f.rig, e);
  if (int8::rig_hash(frig, image_layout(frig, fcfg.feature_stride)) != m.rig_hash_value())
    throw Error(f.rig, "the model was converted for another rig (" + m.rig_name() + ")");

  // int8 first, keeping every stage.
  StageStore store;
  fp::FrameOutput qo;
  {
    // One run with the dumps and every stage kept (its time includes those copies).
    const auto t0 = std::chrono::steady_clock::now();
    run_int8_job(ij, true, qo, store_stage, &store);
    r.int8_ms = ms_since(t0);
  }

  StageComparer comparer(store, m);
  fp::FloatOptions fo;
  fo.threads = threads;
  fo.observer = &comparer;
  FloatJob fj;
  if (from_images) {
    // The image networks camera by camera: the int8 one (the model's, on the session's kernels)
    // keeps every tensor, the float one compares each as it is computed. Then the float
    // decoder on the float features, against the session's stages from the same images.
    FloatJobFiles ff{f.checkpoint, f.config, f.rig, "", "", f.motion, true};
    fj = load_float_model(ff, fo);
    const int8::ImageNetworkModel& img = *m.image_network();
    const ImageLayout& l = m.layout();
    const int8::ImageNetRunner::Memory mem = int8::ImageNetRunner::memory(img.graph);
    ThreadPool pool(threads);
    AlignedVector<uint8_t> arena(mem.arena_bytes), scratch(mem.scratch_per_worker * pool.size());
    int8::ImageNetRunner runner;
    const char* why = nullptr;
    const kernels::Int8Kernels* k = kernels::select_int8_kernels(ij.session->backend(), &why);
    runner.bind(&img.graph, &img.params, l.input_h, l.input_w, k, &pool, arena.data(), scratch.data(),
                mem.scratch_per_worker);
    std::vector<DriftStats> stats(img.graph.tensors.size());
    ImageStore kept;
    kept.t.resize(img.graph.tensors.size());
    ImageCompare cmp;
    cmp.store = &kept;
    cmp.q = &img.params;
    cmp.stats = &stats;
    std::vector<float> one(static_cast<size_t>(img.graph.tensors[img.graph.output].numel()));
    for (const auto* frame : {&f.images, &f.prev_images})
      for (const std::vector<uint8_t>& cam : *frame) {
        runner.run_camera(cam.data(), 3LL * l.input_w, &kept);
        fj.image_net->run({{cam.data(), l.input_h, l.input_w, 3LL * l.input_w}}, one.data(), &cmp);
      }
    for (size_t t = 0; t < stats.size(); ++t) r.image_stages.push_back({img.graph.tensors[t].name, -1, true, stats[t]});
    std::vector<fp::CameraImage> cur, prev;
    for (const auto& c : f.images) cur.push_back({c.data(), l.input_h, l.input_w, 3LL * l.input_w});
    for (const auto& c : f.prev_images) prev.push_back({c.data(), l.input_h, l.input_w, 3LL * l.input_w});
    const NpyArray cf = float_features_from_images(fj, cur);
    const NpyArray pf = prev.empty() ? NpyArray{} : float_features_from_images(fj, prev);
    load_float_frame(fj, f.images_name, prev.empty() ? "" : f.prev_images_name, f.motion, nullptr, &cf,
                     prev.empty() ? nullptr : &pf);
  } else {
    fj = load_float_job({f.checkpoint, f.config, f.rig, f.features, f.prev_features, f.motion}, fo);
  }
  fp::FrameOutput fo_out;
  {
    const auto t0 = std::chrono::steady_clock::now();
    fj.decoder->run(fj.input(), fo_out);
    r.float_ms = ms_since(t0);
  }
  r.stages = comparer.results(m.dims());

  // Dump tensors.
  const int8::DecoderDims& d = m.dims();
  const size_t C = cfg.embed_dims, M = cfg.num_query, K = cfg.num_classes();
  const size_t code = ModelConfig::kCodeSize;
  {
    TensorDrift kp;
    kp.name = "key_pos";
    kp.has_steps = true;
    const size_t frame_rows = static_cast<size_t>(d.cameras) * d.cells;
    for (int fr = 0; fr < d.frames; ++fr) {
      const double step = fr == 0 ? m.key_pos_cur_quant().scale : m.key_pos_past_quant().scale;
      for (int cam = 0; cam < d.cameras; ++cam)
        for (int i = 0; i < d.valid_cells; ++i) {
          const size_t row = fr * frame_rows + static_cast<size_t>(cam) * d.cells + m.valid_cells()[i];
          for (size_t c = 0; c < C; ++c)
            kp.stats.add(fo_out.key_pos[row * C + c], qo.key_pos[row * C + c], step);
        }
    }
    r.outputs.push_back(kp);
    TensorDrift qp;
    qp.name = stage::kQueryPos;
    qp.has_steps = true;
    for (size_t i = 0; i < M * C; ++i)
      qp.stats.add(fo_out.query_pos[i], qo.query_pos[i], m.query_pos_quant().scale);
    r.outputs.push_back(qp);
  }
  for (int l = 0; l < cfg.num_layers; ++l) {
    TensorDrift lo{"layer_out", l, true, {}};
    const double step = m.layers()[l].layer_out.scale;
    for (size_t i = 0; i < M * C; ++i)
      lo.stats.add(fo_out.layer_out[l * M * C + i], qo.layer_out[l * M * C + i], step);
    r.outputs.push_back(lo);
  }
  for (int l = 0; l < cfg.num_layers; ++l) {
    TensorDrift hc{"head_cls", l, false, {}};
    for (size_t i = 0; i < M * K; ++i)
      hc.stats.add(fo_out.head_cls[l * M * K + i], qo.head_cls[l * M * K + i], 0);
    r.outputs.push_back(hc);
  }
  for (int l = 0; l < cfg.num_layers; ++l) {
    TensorDrift hb{"head_box", l, false, {}};
    for (size_t i = 0; i < M * code; ++i)
      hb.stats.add(fo_out.head_box[l * M * code + i], qo.head_box[l * M * code + i], 0);
    r.outputs.push_back(hb);
  }
  r.float_detections = fo_out.detections;
  r.int8_detections = qo.detections;
  r.detections = match_detections(fo_out.detections, qo.detections, score_threshold, match_distance);
  return r;
}

std::string format_drift(const DriftResult& r, bool md) {
  std::ostringstream o;
  char line[256];
  auto fmt_db = [](double v) {
    char b[32];
    if (std::isinf(v)) std::snprintf(b, sizeof b, v > 0 ? "exact" : "-inf");
    else std::snprintf(b, sizeof b, "%.1f", v);
    return std::string(b);
  };
  if (md) {
    o << "## Output tensors\n\n| tensor | layer | cosine | SQNR (dB) | max error | max error (steps) |\n"
         "|---|---|---|---|---|---|\n";
  } else {
    o << "output tensors (dumps), int8 against float:\n"
         "  tensor      layer  cosine      SQNR dB  max error   max error (steps)\n";
  }
  for (const TensorDrift& t : r.outputs) {
    const std::string layer = t.layer < 0 ? "-" : std::to_string(t.layer);
    const std::string steps = t.has_steps ? [&] {
      char b[32];
      std::snprintf(b, sizeof b, "%.2f", t.stats.max_steps);
      return std::string(b);
    }() : std::string("-");
    if (md)
      std::snprintf(line, sizeof line, "| %s | %s | %.6f | %s | %.4g | %s |\n", t.name.c_str(),
                    layer.c_str(), t.stats.cosine(), fmt_db(t.stats.sqnr_db()).c_str(),
                    t.stats.max_abs, steps.c_str());
    else
      std::snprintf(line, sizeof line, "  %-11s %5s  %.6f  %7s  %-10.4g  %s\n", t.name.c_str(),
                    layer.c_str(), t.stats.cosine(), fmt_db(t.stats.sqnr_db()).c_str(),
                    t.stats.max_abs, steps.c_str());
    o << line;
  }
  // Stages: one row per stage, SQNR per layer.
  const int L = r.cfg.num_layers;
  o << (md ? "\n## Intermediate stages: SQNR (dB) per layer\n\n| stage |" : "\nstages, SQNR dB per layer (max error in steps of the stage's own quantisation):\n  stage      ");
  for (int l = 0; l < L; ++l) {
    std::snprintf(line, sizeof line, md ? " layer %d |" : "  layer %-5d", l);
    o << line;
  }
  o << "\n";
  if (md) {
    o << "|---|";
    for (int l = 0; l < L; ++l) o << "---|";
    o << "\n";
  }
  std::vector<std::string> order;
  for (const TensorDrift& t : r.stages)
    if (std::find(order.begin(), order.end(), t.name) == order.end()) order.push_back(t.name);
  for (const std::string& name : order) {
    std::snprintf(line, sizeof line, md ? "| %s |" : "  %-11s", name.c_str());
    o << line;
    for (int l = -1; l < L; ++l)
      for (const TensorDrift& t : r.stages)
        if (t.name == name && t.layer == l) {
          std::snprintf(line, sizeof line, md ? " %s (%.1f) |" : "  %5s (%4.1f)",
                        fmt_db(t.stats.sqnr_db()).c_str(), t.stats.max_steps);
          o << line;
        }
    o << "\n";
  }
  if (!r.image_stages.empty()) {
    o << (md ? "\n## Image network: every tensor, all cameras\n\n| tensor | cosine | SQNR (dB) | max error (steps) |\n|---|---|---|---|\n"
             : "\nimage network (backbone and neck), every tensor over all cameras:\n  tensor                              cosine      SQNR dB  max error (steps)\n");
    for (const TensorDrift& t : r.image_stages) {
      std::snprintf(line, sizeof line, md ? "| %s | %.6f | %s | %.2f |\n" : "  %-35s %.6f  %7s  %.2f\n",
                    t.name.c_str(), t.stats.cosine(), fmt_db(t.stats.sqnr_db()).c_str(), t.stats.max_steps);
      o << line;
    }
  }
  const DetectionDrift& d = r.detections;
  std::snprintf(line, sizeof line,
                "%sdetections with score >= %.2f: float %d, int8 %d, matched %d (%.1f%% of float; "
                "same class, centre within %.2f m), unmatched float %d, unmatched int8 %d\n",
                md ? "\n## Detections\n\n" : "\n", d.score_threshold, d.float_count, d.int8_count,
                d.matched, 100.0 * d.matched_fraction(), d.match_distance,
                d.float_count - d.matched, d.int8_count - d.matched);
  o << line;
  std::snprintf(line, sizeof line,
                "%smatched pairs: mean centre difference %.3f m (max %.3f m), mean score difference %.4f\n",
                md ? "\n" : "", d.mean_center_distance, d.max_center_distance, d.mean_score_difference);
  o << line;
  std::snprintf(line, sizeof line, "%stime: int8 %.1f ms, float %.1f ms (one frame each)\n",
                md ? "\n" : "", r.int8_ms, r.float_ms);
  o << line;
  return o.str();
}

namespace {

nlohmann::ordered_json tensor_json(const TensorDrift& t) {
  nlohmann::ordered_json o;
  o["name"] = t.name;
  o["layer"] = t.layer;
  const double db = t.stats.sqnr_db();
  // JSON has no infinity: an exact tensor has SQNR null and "exact" true.
  o["sqnr_db"] = std::isfinite(db) ? nlohmann::ordered_json(db) : nlohmann::ordered_json(nullptr);
  o["exact"] = t.stats.sum_ee == 0;
  o["cosine"] = t.stats.cosine();
  o["max_error"] = t.stats.max_abs;
  o["max_error_steps"] = t.has_steps ? nlohmann::ordered_json(t.stats.max_steps)
                                     : nlohmann::ordered_json(nullptr);
  // The sums, so that several frames can be pooled: SQNR = 10 log10(sum_xx / sum_ee).
  o["sum_xx"] = t.stats.sum_xx;
  o["sum_ee"] = t.stats.sum_ee;
  o["count"] = t.stats.count;
  return o;
}

}  // namespace

std::string drift_json(const DriftResult& r) {
  nlohmann::ordered_json j;
  j["model"] = r.cfg.name;
  j["outputs"] = nlohmann::ordered_json::array();
  for (const TensorDrift& t : r.outputs) j["outputs"].push_back(tensor_json(t));
  j["stages"] = nlohmann::ordered_json::array();
  for (const TensorDrift& t : r.stages) j["stages"].push_back(tensor_json(t));
  if (!r.image_stages.empty()) {
    j["image_stages"] = nlohmann::ordered_json::array();
    for (const TensorDrift& t : r.image_stages) j["image_stages"].push_back(tensor_json(t));
  }
  const DetectionDrift& d = r.detections;
  nlohmann::ordered_json det;
  det["score_threshold"] = d.score_threshold;
  det["match_distance"] = d.match_distance;
  det["float"] = d.float_count;
  det["int8"] = d.int8_count;
  det["matched"] = d.matched;
  det["matched_fraction"] = d.matched_fraction();
  det["mean_center_distance"] = d.mean_center_distance;
  det["max_center_distance"] = d.max_center_distance;
  det["mean_score_difference"] = d.mean_score_difference;
  j["detections"] = det;
  j["int8_ms"] = r.int8_ms;
  j["float_ms"] = r.float_ms;
  return json_util::dump(j, 1) + "\n";
}

}  // namespace vedet
