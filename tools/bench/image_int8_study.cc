// A measurement, not a product tool: the int8 image backbone and neck (runtime/src/int8/
// image_net_int8.h, quantised from float ranges on calibration frames) against the float path
// on evaluation frames. Prints the pooled SQNR of every stage output and of the neck output,
// and writes each evaluation frame's int8 and float features as .npy, [cameras, C, H, W], for
// the decoder and vedet-eval.
//   vedet-image-int8-study --checkpoint C --config F --rig R --calib DIR... --eval DIR...
//       --out OUTDIR [--threads N]
// A frame directory holds one PNG per camera at the network input size: <camera name>.png
// (generate.py --png) or cam<i>.png, in rig order.
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "../cli.h"
#include "convert/image_quant.h"
#include "int8/image_net_int8.h"
#include "kernels/int8_kernels.h"
#include "vedet/error.h"
#include "vedet/host/checkpoint.h"
#include "vedet/host/float_job.h"
#include "vedet/host/inputs.h"

namespace {

using vedet::Error;

std::vector<cv::Mat> frame_images(const std::string& dir, const vedet::Rig& rig, int h, int w) {
  std::vector<cv::Mat> out;
  for (size_t i = 0; i < rig.cameras.size(); ++i) {
    std::string p = dir + "/" + rig.cameras[i].name + ".png";
    struct stat st;
    if (stat(p.c_str(), &st) != 0) p = dir + "/cam" + std::to_string(i) + ".png";
    cv::Mat m = cv::imread(p, cv::IMREAD_COLOR);
    if (m.empty()) throw Error(p, "cannot read the image");
    if (m.rows != h || m.cols != w) throw Error(p, "not at the network input size");
    out.push_back(m);
  }
  return out;
}

struct Sums {
  double sig = 0, err = 0;
};

// Dequantised int8 tensors against the float ones, pooled per tensor.
struct StageCompare : vedet::int8::Int8ImageNet::Observer {
  const vedet::int8::ImageNetQuant* q = nullptr;
  std::map<int, std::vector<float>>* float_values = nullptr;
  std::map<int, Sums>* sums = nullptr;
  void observe(int t, const int8_t* data, int64_t pixels, int c, int ld) override {
    auto it = float_values->find(t);
    if (it == float_values->end()) return;
    const double s = q->tensors[t].scale;
    const int z = q->tensors[t].zero_point;
    Sums& acc = (*sums)[t];
    for (int64_t p = 0; p < pixels; ++p)
      for (int ch = 0; ch < c; ++ch) {
        const double f = it->second[p * c + ch], v = s * (data[p * ld + ch] - z);
        acc.sig += f * f;
        acc.err += (v - f) * (v - f);
      }
  }
};

struct FloatCapture : vedet::fp::ImageObserver {
  const std::vector<bool>* keep = nullptr;
  std::map<int, std::vector<float>>* values = nullptr;
  void observe(int t, const float* data, int64_t pixels, int c, int ld) override {
    if (!(*keep)[t]) return;
    std::vector<float>& v = (*values)[t];
    v.resize(static_cast<size_t>(pixels) * c);
    for (int64_t p = 0; p < pixels; ++p)
      for (int ch = 0; ch < c; ++ch) v[p * c + ch] = data[p * ld + ch];
  }
};

int run(int argc, char** argv) {
  const vedet::cli::Args a(argc, argv, {"checkpoint", "config", "rig", "out", "threads", "repeats"},
                           {"calib", "eval"}, {});
  vedet::FloatJobFiles files{a.need("checkpoint"), a.need("config"), a.need("rig"), "", "", "", true};
  vedet::fp::FloatOptions opt;
  opt.threads = a.get_int("threads", 0);
  vedet::FloatJob job = vedet::load_float_model(files, opt);
  const vedet::ImageLayout layout = vedet::image_layout(job.rig, job.cfg.feature_stride);
  const vedet::BackboneConfig& bb = job.cfg.backbone;
  vedet::ImageGraph g;
  if (std::string e = vedet::build_image_graph(bb, job.cfg.embed_dims, layout.pad_h, layout.pad_w, &g); !e.empty())
    throw Error(files.config, e);
  const vedet::TensorMap tensors = vedet::read_checkpoint(files.checkpoint);
  const vedet::fp::ImageNetWeights w = vedet::image_net_weights(tensors, g, "backbone", files.checkpoint);
  vedet::fp::FloatImageNet& fnet = *job.image_net;
  const int ih = layout.input_h, iw = layout.input_w, cams = static_cast<int>(job.rig.cameras.size());
  auto camera_images = [&](const std::vector<cv::Mat>& m) {
    std::vector<vedet::fp::CameraImage> v;
    for (const cv::Mat& x : m) v.push_back({x.data, x.rows, x.cols, static_cast<int64_t>(x.step[0])});
    return v;
  };
  const vedet::ImageTensor& o = g.tensors[g.output];
  std::vector<float> feats(static_cast<size_t>(cams) * o.numel());

  vedet::ImageRangeObserver ranges(g.tensors.size());
  for (const std::string& d : a.all("calib"))
    fnet.run(camera_images(frame_images(d, job.rig, ih, iw)), feats.data(), &ranges);
  const vedet::int8::ImageNetQuant q = vedet::quantize_image_net(g, bb, w, ranges);
  const char* why = nullptr;
  const vedet::kernels::Int8Kernels* k = vedet::kernels::select_int8_kernels("auto", &why);
  vedet::int8::Int8ImageNet net(g, q, ih, iw, *k, opt.threads);
  std::printf("int8 arena %.1f MB (one camera), %s kernels\n", net.arena_bytes() / 1e6, k->name);

  // Stage outputs (a stage's last tensor) and the neck's output.
  std::vector<bool> keep(g.tensors.size(), false);
  std::vector<int> report;
  for (size_t t = 1; t < g.tensors.size(); ++t) {
    const std::string& n = g.tensors[t].name;
    const bool next_differs = t + 1 >= g.tensors.size() ||
                              g.tensors[t + 1].name.compare(0, n.find('.', 13), n, 0, n.find('.', 13)) != 0;
    if (static_cast<int>(t) == g.output || next_differs) {
      keep[t] = true;
      report.push_back(static_cast<int>(t));
    }
  }
  std::map<int, Sums> sums;
  const std::string out_dir = a.need("out");
  mkdir(out_dir.c_str(), 0755);
  double ms_int8 = 0, ms_float = 0;
  int frames = 0;
  std::vector<float> chw(static_cast<size_t>(o.numel()));
  for (const std::string& d : a.all("eval")) {
    const std::vector<cv::Mat> imgs = frame_images(d, job.rig, ih, iw);
    std::vector<float> int8_feats(feats.size());
    for (int c = 0; c < cams; ++c) {
      std::map<int, std::vector<float>> fvals;
      FloatCapture cap;
      cap.keep = &keep;
      cap.values = &fvals;
      auto t0 = std::chrono::steady_clock::now();
      fnet.run(camera_images({imgs[c]}), feats.data() + static_cast<size_t>(c) * o.numel(), &cap);
      auto t1 = std::chrono::steady_clock::now();
      StageCompare cmp;
      cmp.q = &q;
      cmp.float_values = &fvals;
      cmp.sums = &sums;
      net.set_observer(&cmp);
      auto t2 = std::chrono::steady_clock::now();
      net.run_camera(imgs[c].data, static_cast<int64_t>(imgs[c].step[0]));
      auto t3 = std::chrono::steady_clock::now();
      net.output_float(int8_feats.data() + static_cast<size_t>(c) * o.numel());
      ms_float += std::chrono::duration<double, std::milli>(t1 - t0).count();
      ms_int8 += std::chrono::duration<double, std::milli>(t3 - t2).count();
    }
    std::string id = d;
    while (!id.empty() && id.back() == '/') id.pop_back();
    id = id.substr(id.find_last_of('/') + 1);
    vedet::save_npy(out_dir + "/" + id + "_int8.npy", int8_feats.data(), {cams, o.c, o.h, o.w});
    vedet::save_npy(out_dir + "/" + id + "_float.npy", feats.data(), {cams, o.c, o.h, o.w});
    ++frames;
  }
  std::printf("pooled over %d frame(s) x %d cameras, int8 against float (observer on: times "
              "include the comparison): float %.0f ms, int8 %.0f ms per camera\n",
              frames, cams, ms_float / (frames * cams), ms_int8 / (frames * cams));
  // Speed, without observers: the first evaluation frame's first camera, float and int8
  // interleaved, `repeats` times each; median and range.
  {
    const std::vector<cv::Mat> imgs = frame_images(a.all("eval").front(), job.rig, ih, iw);
    net.set_observer(nullptr);
    const int repeats = a.get_int("repeats", 3);
    std::vector<double> tf, ti;
    for (int r = 0; r < repeats; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      fnet.run(camera_images({imgs[0]}), feats.data());
      auto t1 = std::chrono::steady_clock::now();
      net.run_camera(imgs[0].data, static_cast<int64_t>(imgs[0].step[0]));
      auto t2 = std::chrono::steady_clock::now();
      tf.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      ti.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
    }
    std::sort(tf.begin(), tf.end());
    std::sort(ti.begin(), ti.end());
    const double macs = static_cast<double>(g.multiply_adds());
    std::printf("one camera, %d runs each, interleaved: float %.1f ms (%.1f-%.1f), int8 %.1f ms "
                "(%.1f-%.1f); int8 / float speed %.2fx; %.2f G multiply-adds: float %.1f, int8 %.1f "
                "GOPS\n",
                repeats, tf[tf.size() / 2], tf.front(), tf.back(), ti[ti.size() / 2], ti.front(),
                ti.back(), tf[tf.size() / 2] / ti[ti.size() / 2], macs / 1e9,
                2 * macs / (tf[tf.size() / 2] * 1e6), 2 * macs / (ti[ti.size() / 2] * 1e6));
  }
  std::printf("  %-48s %10s\n", "tensor", "SQNR dB");
  for (int t : report) {
    const Sums& s = sums[t];
    std::printf("  %-48s %10.1f\n", g.tensors[t].name.c_str(), 10 * std::log10(s.sig / std::max(s.err, 1e-30)));
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-image-int8-study", [&] { return run(argc, argv); });
}
