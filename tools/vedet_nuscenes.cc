// vedet-nuscenes: a nuScenes-format dataroot's tables to a rig, a frame manifest and per-sample
// motion files (docs/nuscenes.md).
#include <sys/stat.h>

#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstdlib>

#include "cli.h"
#include "vedet/host/inputs.h"
#include "vedet/host/nuscenes.h"

namespace {

const char kUsage[] =
    "usage: vedet-nuscenes --dataroot DIR [--dataset-version v1.0-trainval]\n"
    "                      (--scene NAME... | --sample TOKEN... | --all-scenes)\n"
    "                      --input-size HxW [--pad-divisor 32] [--frames 1|2]\n"
    "                      [--rig-sample TOKEN] [--features-dir DIR] [--motion-dir DIR]\n"
    "                      --rig-out RIG.json --manifest-out MANIFEST.json\n"
    "Reads DIR/DATASET_VERSION/{scene,sample,sample_data,calibrated_sensor,ego_pose,sensor}.json and\n"
    "writes the rig of the selected samples (one calibration: one log), a manifest of their\n"
    "frames in scene order for vedet-run --manifest, and with --motion-dir one motion file\n"
    "per sample (SAMPLE_TOKEN.json) for vedet-run --motion.\n"
    "--input-size: the network input (e.g. 640x1600 for the released model).\n"
    "--frames 2 (default): each sample's past frame as the released model's test pipeline picks\n"
    "it, its camera extrinsics in the sample's lidar frame, and dt per camera.\n"
    "--rig-sample: the rig as that sample's cameras compose with the ego poses at their\n"
    "timestamps (mmdet3d's info files); default: the static calibration, inv(lidar2ego) *\n"
    "cam2ego. Either way the tool reports how far the samples' own compositions differ.\n"
    "--features-dir: the manifest names each frame's features DIR/CAPTURE.npy, CAPTURE being\n"
    "the first camera's sample_data token (the past frame's likewise).\n"
    "--help: this text. --version: the version and git commit. --flag=value works as\n"
    "--flag value.\n";

std::pair<int, int> size_arg(const std::string& v) {
  int h = 0, w = 0;
  char tail = 0;
  if (std::sscanf(v.c_str(), "%dx%d%c", &h, &w, &tail) != 2 || h <= 0 || w <= 0 || h > 16384 || w > 16384)
    throw vedet::cli::UsageError{"--input-size must be HxW, e.g. 640x1600, got '" + v + "'"};
  return {h, w};
}

std::string absolute(const std::string& p) {
  char buf[PATH_MAX];
  if (!realpath(p.c_str(), buf)) throw vedet::Error(p, "no such directory");
  return buf;
}

int run(int argc, char** argv) {
  using vedet::cli::Args;
  using vedet::cli::UsageError;
  const Args a(argc, argv,
               {"dataroot", "dataset-version", "input-size", "pad-divisor", "frames", "rig-sample",
                "features-dir", "motion-dir", "rig-out", "manifest-out"},
               {"scene", "sample"}, {"all-scenes"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  const std::string dataroot = a.need("dataroot");
  const std::string version = a.get("dataset-version", "v1.0-trainval");
  const int selections = a.has("scene") + a.has("sample") + a.has("all-scenes");
  if (selections != 1) throw UsageError{"give one of --scene, --sample or --all-scenes"};
  vedet::nuscenes::PrepareOptions o;
  o.scenes = a.all("scene");
  o.samples = a.all("sample");
  std::tie(o.input_h, o.input_w) = size_arg(a.need("input-size"));
  o.pad_divisor = a.get_int("pad-divisor", 32);
  if (o.pad_divisor <= 0) throw UsageError{"--pad-divisor must be positive"};
  o.frames = a.get_int("frames", 2);
  if (o.frames != 1 && o.frames != 2) throw UsageError{"--frames must be 1 or 2"};
  if (a.has("motion-dir") && o.frames != 2) throw UsageError{"--motion-dir needs --frames 2"};
  o.rig_sample = a.get("rig-sample");
  o.write_features = a.has("features-dir");
  const std::string rig_out = a.need("rig-out"), manifest_out = a.need("manifest-out");

  // The tables are the inputs no output may replace.
  std::vector<vedet::NamedPath> in;
  std::vector<std::string> in_paths;
  for (const char* t : {"scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor"}) {
    in.push_back({"dataroot", dataroot + "/" + version + "/" + t + ".json"});
    in_paths.push_back(in.back().path);
  }
  const std::string problem =
      vedet::same_file_problem(in, {{"rig-out", rig_out}, {"manifest-out", manifest_out}});
  if (!problem.empty()) throw vedet::SameFileError(problem);
  vedet::protect_inputs(in_paths);

  const vedet::nuscenes::Tables t = vedet::nuscenes::load_tables(dataroot, version);
  vedet::nuscenes::Prepared p = vedet::nuscenes::prepare(t, o);
  const std::string source = "nuScenes " + version + " (" + p.rig.name + "), " +
                             (o.rig_sample.empty() ? "static calibration: camera-to-lidar = "
                                                     "inv(lidar2ego) * cam2ego"
                                                   : "camera-to-lidar composed at sample " + o.rig_sample) +
                             "; written by vedet-nuscenes. nuScenes data is CC BY-NC-SA 4.0.";
  if (std::string e = vedet::validate_rig(p.rig, 1); !e.empty()) throw vedet::Error(rig_out, e);
  p.manifest.source = "nuScenes " + version;
  p.manifest.dataroot = absolute(dataroot);
  if (a.has("features-dir")) p.manifest.features_dir = absolute(a.get("features-dir"));
  if (a.has("motion-dir")) {
    const std::string dir = a.get("motion-dir");
    if (mkdir(dir.c_str(), 0755) != 0 && errno != EEXIST) throw vedet::Error(dir, "cannot create directory");
    for (const vedet::ManifestFrame& f : p.manifest.frames)
      vedet::write_file_atomic(dir + "/" + f.id + ".json", vedet::motion_json(f.past->motion));
  }
  vedet::write_file_atomic(rig_out, vedet::rig_json(p.rig, source));
  vedet::write_file_atomic(manifest_out, vedet::manifest_json(p.manifest));

  int repeated = 0;
  for (const vedet::ManifestFrame& f : p.manifest.frames) repeated += f.past && f.past->repeats_current;
  std::fprintf(stderr, "vedet-nuscenes: %zu samples; rig '%s' (%s, %dx%d -> %dx%d)\n",
               p.manifest.frames.size(), p.rig.name.c_str(),
               o.rig_sample.empty() ? "static calibration" : "composed at --rig-sample",
               p.rig.original_h, p.rig.original_w, p.rig.input_h, p.rig.input_w);
  std::fprintf(stderr,
               "vedet-nuscenes: the samples' own camera-to-lidar compositions differ from the rig "
               "by up to %.4f deg and %.4f m\n",
               p.max_rotation_deviation_deg, p.max_translation_deviation_m);
  if (repeated)
    std::fprintf(stderr,
                 "vedet-nuscenes: %d samples have no earlier frame; their past frame repeats the "
                 "current images (dt %.3f s), as the official pipeline does\n",
                 repeated, vedet::nuscenes::kRepeatedFrameDt);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-nuscenes", [&] { return run(argc, argv); });
}
