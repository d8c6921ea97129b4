#include "camera_picture.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <cmath>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "vedet/error.h"
#include "vedet/image_resize.h"

namespace vedet {

namespace {

constexpr double kNear = 0.1;  // near plane of the edge clipping (metres, camera z)
constexpr int kShift = 4;      // fixed-point bits of the line end points
constexpr int kGap = 3;        // pixels between the tiles

std::string size_text(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

// Liang-Barsky clip of the segment a-b to the rectangle [x0, x1] x [y0, y1]; false: outside.
bool clip_2d(cv::Point2d& a, cv::Point2d& b, double x0, double y0, double x1, double y1) {
  double t0 = 0, t1 = 1;
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double p[4] = {-dx, dx, -dy, dy};
  const double q[4] = {a.x - x0, x1 - a.x, a.y - y0, y1 - a.y};
  for (int i = 0; i < 4; ++i) {
    if (p[i] == 0) {
      if (q[i] < 0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0) {
      if (t > t1) return false;
      t0 = std::max(t0, t);
    } else {
      if (t < t0) return false;
      t1 = std::min(t1, t);
    }
  }
  const cv::Point2d a0 = a;
  a = a0 + cv::Point2d(dx, dy) * t0;
  b = a0 + cv::Point2d(dx, dy) * t1;
  return true;
}

cv::Point fixed(const cv::Point2d& p) {
  return cv::Point(static_cast<int>(std::lround(p.x * (1 << kShift))),
                   static_cast<int>(std::lround(p.y * (1 << kShift))));
}

// One camera tile: the image scaled to the tile and the projection into it.
struct Tile {
  cv::Mat img;
  cv::Matx33d k;      // intrinsics as used
  cv::Matx44d lidar2cam;
  double sx = 1, sy = 1;  // input pixel -> tile pixel (pixel centres at integer coordinates)

  cv::Point2d to_tile(const cv::Vec3d& pc) const {
    const cv::Vec3d uv = k * pc;
    return {(uv[0] / uv[2] + 0.5) * sx - 0.5, (uv[1] / uv[2] + 0.5) * sy - 0.5};
  }
  cv::Vec3d to_cam(const cv::Vec3d& p) const {
    const cv::Vec4d c = lidar2cam * cv::Vec4d(p[0], p[1], p[2], 1.0);
    return {c[0], c[1], c[2]};
  }
  bool inside(const cv::Point2d& p) const {
    return p.x >= 0 && p.y >= 0 && p.x < img.cols && p.y < img.rows;
  }

  // A 3D segment (camera frame), clipped to z >= kNear and to the tile.
  void segment(cv::Vec3d a, cv::Vec3d b, const cv::Scalar& col, int thickness, bool dashed) {
    if (a[2] < kNear && b[2] < kNear) return;
    if (a[2] < kNear) a = a + (b - a) * ((kNear - a[2]) / (b[2] - a[2]));
    if (b[2] < kNear) b = b + (a - b) * ((kNear - b[2]) / (a[2] - b[2]));
    cv::Point2d pa = to_tile(a), pb = to_tile(b);
    if (!clip_2d(pa, pb, -4, -4, img.cols + 3, img.rows + 3)) return;
    if (!dashed) {
      cv::line(img, fixed(pa), fixed(pb), col, thickness, cv::LINE_AA, kShift);
      return;
    }
    const double len = cv::norm(pb - pa), dash = 7, gap = 5;
    for (double t = 0; t < len; t += dash + gap) {
      const double e = std::min(len, t + dash);
      cv::line(img, fixed(pa + (pb - pa) * (t / len)), fixed(pa + (pb - pa) * (e / len)), col,
               thickness, cv::LINE_AA, kShift);
    }
  }

  void text(const std::string& s, cv::Point org, double font, const cv::Scalar& col) {
    cv::putText(img, s, org, cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(img, s, org, cv::FONT_HERSHEY_SIMPLEX, font, col, 1, cv::LINE_AA);
  }

  void box(const Detection& d, const BevLayer& layer, const std::string& label) {
    // Corner index = 4*top + 2*left + front: length l along the heading (cos yaw, sin yaw),
    // width w across it (to the left), height h up from the bottom centre.
    const double c = std::cos(d.yaw), s = std::sin(d.yaw);
    cv::Vec3d pc[8];
    for (int i = 0; i < 8; ++i) {
      const double a = (i & 1 ? 0.5 : -0.5) * d.size[1];
      const double b = (i & 2 ? 0.5 : -0.5) * d.size[0];
      const double z = i & 4 ? d.size[2] : 0.0;
      pc[i] = to_cam({d.center[0] + c * a - s * b, d.center[1] + s * a + c * b, d.center[2] + z});
    }
    bool any_front = false;
    for (const cv::Vec3d& p : pc) any_front = any_front || p[2] >= kNear;
    if (!any_front) return;
    static const int edges[12][2] = {{0, 2}, {2, 6}, {6, 4}, {4, 0},   // back face and
                                     {0, 1}, {2, 3}, {4, 5}, {6, 7},   // the four long edges
                                     {1, 3}, {3, 7}, {7, 5}, {5, 1}};  // front face
    const cv::Scalar col = layer_colour(layer, d.label);
    const int t = std::max(1, layer.thickness);
    for (int e = 0; e < 12; ++e)
      segment(pc[edges[e][0]], pc[edges[e][1]], col, e >= 8 && !layer.ground_truth ? t + 1 : t,
              layer.dashed);
    // The front face (heading): a cross.
    segment(pc[1], pc[7], col, 1, layer.dashed);
    segment(pc[3], pc[5], col, 1, layer.dashed);
    if (label.empty()) return;
    // Label above the highest visible top corner.
    bool found = false;
    cv::Point2d top;
    for (int i = 4; i < 8; ++i) {
      if (pc[i][2] < kNear) continue;
      const cv::Point2d p = to_tile(pc[i]);
      if (!inside(p)) continue;
      if (!found || p.y < top.y) top = p;
      found = true;
    }
    if (!found) return;
    int base = 0;
    const cv::Size ts = cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &base);
    const int x = std::clamp(static_cast<int>(top.x) - ts.width / 2, 1,
                             std::max(1, img.cols - ts.width - 1));
    const int y = std::clamp(static_cast<int>(top.y) - 5, ts.height + 1, img.rows - base - 1);
    text(label, cv::Point(x, y), 0.4, col);
  }
};

// Tile order: as a driver sees the nuScenes rig (front row, back row, left to right), or
// the rig's order.
std::vector<int> tile_order(const PictureCameras& cams) {
  static const char* const seen[6] = {"CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT",
                                      "CAM_BACK_LEFT",  "CAM_BACK",  "CAM_BACK_RIGHT"};
  std::vector<int> order;
  if (cams.cameras.size() == 6)
    for (const char* name : seen)
      for (int i = 0; i < 6; ++i)
        if (cams.cameras[static_cast<size_t>(i)].name == name) {
          order.push_back(i);
          break;
        }
  if (order.size() == 6) {
    std::vector<int> sorted = order;
    std::sort(sorted.begin(), sorted.end());
    if (std::unique(sorted.begin(), sorted.end()) == sorted.end()) return order;
  }
  order.clear();
  for (size_t i = 0; i < cams.cameras.size(); ++i) order.push_back(static_cast<int>(i));
  return order;
}

}  // namespace

namespace {

// Points file descriptor 2 at /dev/null for its lifetime (decoders that print to stderr).
class QuietStderr {
 public:
  QuietStderr() {
#ifdef VEDET_FUZZING
    return;  // a crash inside a decoder must keep its report
#endif
    std::fflush(stderr);
    saved_ = ::dup(2);
    const int null_fd = ::open("/dev/null", O_WRONLY);
    if (saved_ >= 0 && null_fd >= 0) ::dup2(null_fd, 2);
    if (null_fd >= 0) ::close(null_fd);
  }
  ~QuietStderr() {
    std::fflush(stderr);
    if (saved_ >= 0) {
      ::dup2(saved_, 2);
      ::close(saved_);
    }
  }
  QuietStderr(const QuietStderr&) = delete;
  QuietStderr& operator=(const QuietStderr&) = delete;

 private:
  int saved_ = -1;
};

// The width and height a PNG (IHDR) or JPEG (its SOFn segment) header declares; false when the
// header does not give them.
bool header_size(const std::vector<unsigned char>& b, bool png, long* w, long* h) {
  auto be16 = [&](size_t i) { return static_cast<long>(b[i]) << 8 | b[i + 1]; };
  auto be32 = [&](size_t i) { return be16(i) << 16 | be16(i + 2); };
  if (png) {
    if (b.size() < 24 || b[12] != 'I' || b[13] != 'H' || b[14] != 'D' || b[15] != 'R') return false;
    *w = be32(16);
    *h = be32(20);
    return true;
  }
  size_t i = 2;
  while (i + 4 <= b.size()) {
    if (b[i] != 0xff) return false;
    const unsigned char m = b[i + 1];
    if (m == 0xff) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0x01 || (m >= 0xd0 && m <= 0xd8)) {  // markers without a length
      i += 2;
      continue;
    }
    if (m == 0xda || m == 0xd9) return false;  // scan data or end before any frame header
    const bool sof = m >= 0xc0 && m <= 0xcf && m != 0xc4 && m != 0xc8 && m != 0xcc;
    if (sof) {
      if (i + 9 > b.size()) return false;
      *h = be16(i + 5);
      *w = be16(i + 7);
      return true;
    }
    i += 2 + static_cast<size_t>(be16(i + 2));
  }
  return false;
}

}  // namespace

std::vector<cv::Mat> load_camera_images(const PictureCameras& cams,
                                        const std::vector<std::string>& files,
                                        const std::string& flag) {
  if (files.size() != cams.cameras.size())
    throw Error("--" + flag, std::to_string(files.size()) + " image(s) given; the rig has " +
                                       std::to_string(cams.cameras.size()) +
                                       " cameras (one image per camera, in rig order)");
  const ImageLayout& l = cams.layout;
  const bool can_resize = l.resized_h >= l.input_h && l.resized_w >= l.input_w &&
                          l.crop_top >= 0 && l.crop_left >= 0 &&
                          l.crop_top + l.input_h <= l.resized_h &&
                          l.crop_left + l.input_w <= l.resized_w && cams.original_h > 0 &&
                          cams.original_w > 0;
  std::vector<cv::Mat> out;
  for (const std::string& f : files) {
    // Read here rather than by cv::imread, which logs its own warning for a missing file.
    std::ifstream in(f, std::ios::binary);
    if (!in) throw Error(f, "cannot open the image file");
    const std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)),
                                           std::istreambuf_iterator<char>());
    if (in.bad()) throw Error(f, "cannot read the image file");
    // Only PNG and JPEG reach OpenCV's decoders: its others (DICOM, TIFF, JPEG 2000, ...) are
    // no camera format, and one of them aborts the process on a malformed file (a GDCM
    // assertion; tests/fuzz/regressions/camera_image).
    static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    const bool is_png = bytes.size() >= 8 && std::equal(kPng, kPng + 8, bytes.begin());
    const bool is_jpeg = bytes.size() >= 3 && bytes[0] == 0xff && bytes[1] == 0xd8 && bytes[2] == 0xff;
    if (!is_png && !is_jpeg) throw Error(f, "not a PNG or JPEG file");
    // A truncated PNG or JPEG decodes to a partly grey image with only a decoder warning:
    // refuse it by its container first (a PNG ends with its IEND chunk, a JPEG with EOI).
    static const unsigned char kIend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82};
    if (is_png && (bytes.size() < 20 || !std::equal(kIend, kIend + 12, bytes.end() - 12)))
      throw Error(f, "truncated PNG (no IEND chunk at the end)");
    // The declared size first: a small file may declare a huge image (a decompression bomb:
    // a 264-byte JPEG made OpenCV allocate 538 MB), and only two sizes are ever accepted.
    long hw = 0, hh = 0;
    if (!header_size(bytes, is_png, &hw, &hh))
      throw Error(f, is_png ? "not a well-formed PNG (no IHDR header)"
                            : "not a well-formed JPEG (no frame header before its image data)");
    const bool input_size = hw == l.input_w && hh == l.input_h;
    const bool original_size = hw == cams.original_w && hh == cams.original_h;
    if (!input_size && !(original_size && can_resize))
      throw Error(f, "image is " + std::to_string(hw) + "x" + std::to_string(hh) +
                         (can_resize ? "; expected the rig's original " + size_text(cams.original_w, cams.original_h) +
                                           " or input " + size_text(l.input_w, l.input_h)
                                     : "; expected the input " + size_text(l.input_w, l.input_h) +
                                           " (the model's original size gives no usable resize and crop)"));
    if (is_jpeg) {
      size_t end = bytes.size();
      while (end > 2 && bytes[end - 1] == 0) --end;  // some writers pad with zeros
      if (end < 4 || bytes[end - 2] != 0xff || bytes[end - 1] != 0xd9)
        throw Error(f, "truncated JPEG (no end-of-image marker)");
    }
    cv::Mat img;
    try {
      // As decoded, not converted: a grey, 16-bit or 4-channel file is refused below rather
      // than silently made into the 8-bit colour image the network was trained on.
      // libpng prints its own "libpng error: ..." for a corrupt file: keep stderr to the one
      // line of the tool while decoding.
      const QuietStderr quiet;
      if (!bytes.empty()) img = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception&) {
      img.release();
    }
    if (img.empty()) throw Error(f, "not an image OpenCV can read (or truncated)");
    if (img.depth() != CV_8U)
      throw Error(f, "has " + std::string(img.depth() == CV_16U ? "16" : "non-8") +
                         "-bit samples; camera images must be 8-bit colour");
    if (img.channels() != 3)
      throw Error(f, "has " + std::to_string(img.channels()) + " channel(s) (" +
                         (img.channels() == 1 ? "grey" : img.channels() == 4 ? "with alpha" : "not colour") +
                         "); camera images must be 8-bit colour with 3 channels");
    if (img.cols == l.input_w && img.rows == l.input_h) {
      out.push_back(img);
      continue;
    }
    if (img.cols == cams.original_w && img.rows == cams.original_h && can_resize) {
      // The test-time preparation of the released pipeline: PIL's bicubic resize by `scale`,
      // then the crop to the input size (vedet/image_resize.h).
      CameraImageResizer resizer;
      const std::string e = resizer.prepare(img.rows, img.cols, l);
      if (!e.empty()) throw Error(f, e);
      std::vector<uint8_t> scratch(resizer.scratch_bytes());
      cv::Mat prepared(l.input_h, l.input_w, CV_8UC3);
      resizer.run(img.data, static_cast<int64_t>(img.step[0]), prepared.data,
                  static_cast<int64_t>(prepared.step[0]), scratch.data());
      out.push_back(prepared);
      continue;
    }
    if (!can_resize)
      throw Error(f, "image is " + size_text(img.cols, img.rows) + "; expected the input " +
                         size_text(l.input_w, l.input_h) +
                         " (the model's original size gives no usable resize and crop)");
    throw Error(f, "image is " + size_text(img.cols, img.rows) + "; expected the rig's original " +
                       size_text(cams.original_w, cams.original_h) + " or input " +
                       size_text(l.input_w, l.input_h));
  }
  return out;
}

void write_camera_picture_png(const std::string& path, const ModelConfig& cfg,
                              const PictureCameras& cams, const std::vector<cv::Mat>& images,
                              const std::vector<BevLayer>& layers, float min_score) {
  if (images.size() != cams.cameras.size() || cams.cameras.empty())
    throw Error(path, "one image per camera is needed for the picture");
  const ImageLayout& l = cams.layout;
  const int tile_w = l.input_w < 480 ? 480 : std::min(l.input_w, 640);
  const int tile_h = std::max(1, static_cast<int>(std::lround(double(l.input_h) * tile_w / l.input_w)));
  const std::vector<int> order = tile_order(cams);
  const int n = static_cast<int>(order.size());
  const int cols = std::min(n, 3), rows = (n + 2) / 3;
  const int mosaic_w = cols * tile_w + (cols + 1) * kGap;
  const int mosaic_h = rows * tile_h + (rows + 1) * kGap;
  const int legend_h = 26 * static_cast<int>(layers.size() + 1);
  const int bev_side = std::max(mosaic_h + legend_h, 640);
  cv::Mat canvas(bev_side, mosaic_w + bev_side, CV_8UC3, cv::Scalar(20, 20, 20));

  for (int t = 0; t < n; ++t) {
    const int ci = order[static_cast<size_t>(t)];
    const PictureCamera& cam = cams.cameras[static_cast<size_t>(ci)];
    const cv::Mat& src = images[static_cast<size_t>(ci)];
    Tile tile;
    cv::resize(src, tile.img, cv::Size(tile_w, tile_h), 0, 0,
               tile_w > src.cols ? cv::INTER_LINEAR : cv::INTER_AREA);
    tile.sx = static_cast<double>(tile_w) / src.cols;
    tile.sy = static_cast<double>(tile_h) / src.rows;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) tile.k(r, c) = cam.intrinsics[r][c];
    cv::Matx44d e;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) e(r, c) = cam.cam2lidar[r][c];
    tile.lidar2cam = e.inv();
    for (const BevLayer& layer : layers)
      for (const Detection& d : *layer.detections) {
        if (!layer_shows(layer, d, min_score)) continue;
        const std::string label =
            layer.ground_truth
                ? std::string()
                : (d.label >= 0 && d.label < cfg.num_classes() ? cfg.classes[static_cast<size_t>(d.label)]
                                                               : "class " + std::to_string(d.label)) +
                      cv::format(" %.2f", d.score);
        tile.box(d, layer, label);
      }
    tile.text(cam.name.empty() ? "camera " + std::to_string(ci) : cam.name, cv::Point(6, 18), 0.5,
              cv::Scalar(255, 255, 255));
    const int x = kGap + (t % 3) * (tile_w + kGap), y = kGap + (t / 3) * (tile_h + kGap);
    tile.img.copyTo(canvas(cv::Rect(x, y, tile_w, tile_h)));
  }
  // Legend under the mosaic.
  int ly = mosaic_h + 20;
  for (const BevLayer& layer : layers) {
    const std::string s = layer.name + (layer.ground_truth ? " (white" : " (class colours") +
                          (layer.dashed ? ", dashed)" : ", solid)");
    cv::putText(canvas, s, cv::Point(12, ly), cv::FONT_HERSHEY_SIMPLEX, 0.55,
                cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
    ly += 26;
  }
  cv::putText(canvas,
              "cross and thick edges: front face (heading); detections with score >= " +
                  cv::format("%.2f", min_score),
              cv::Point(12, ly), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(200, 200, 200), 1,
              cv::LINE_AA);
  draw_bev(cfg, layers, min_score, bev_side).copyTo(canvas(cv::Rect(mosaic_w, 0, bev_side, bev_side)));
  write_png(path, canvas);
}

PictureCameras rig_cameras(const Rig& rig, int feature_stride) {
  PictureCameras cams;
  cams.layout = image_layout(rig, feature_stride);
  cams.original_h = rig.original_h;
  cams.original_w = rig.original_w;
  for (const RigCamera& c : rig.cameras)
    cams.cameras.push_back({c.name, intrinsics_as_used(c.intrinsic, cams.layout), c.cam2lidar});
  return cams;
}

std::vector<std::string> camera_names(const PictureCameras& cams) {
  std::vector<std::string> names;
  for (const PictureCamera& c : cams.cameras) names.push_back(c.name);
  return names;
}

std::vector<std::string> camera_files_in(const std::string& dir, const std::vector<std::string>& names) {
  struct stat st;
  if (stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw Error(dir, "is not a directory of camera images");
  std::vector<std::string> out;
  for (const std::string& name : names) {
    std::string found;
    for (const char* ext : {".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG"})
      if (stat((dir + "/" + name + ext).c_str(), &st) == 0) {
        found = dir + "/" + name + ext;
        break;
      }
    if (found.empty())
      throw Error(dir, "has no image for camera " + printable(name) + " (" + printable(name) +
                           ".png, .jpg or .jpeg)");
    out.push_back(found);
  }
  return out;
}

std::vector<std::vector<uint8_t>> packed_pixels(const std::vector<cv::Mat>& images) {
  std::vector<std::vector<uint8_t>> out;
  for (const cv::Mat& m : images) {
    const size_t row = static_cast<size_t>(m.cols) * 3;
    out.emplace_back(row * static_cast<size_t>(m.rows));
    for (int r = 0; r < m.rows; ++r) std::memcpy(out.back().data() + r * row, m.ptr(r), row);
  }
  return out;
}

}  // namespace vedet
