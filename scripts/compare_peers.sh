#!/usr/bin/env bash
# Times this runtime's int8 path (every backend the CPU runs), its float path, PyTorch fp32,
# PyTorch dynamic int8 (oneDNN), Debian's XNNPACK qs8, ONNX Runtime and OpenVINO (fp32 and each
# one's own int8 quantisation of the exported decoder), PyTorch 2 (fp32, dynamic int8) and LiteRT
# with XNNPACK (fp32, dynamic int8) on the released model's shapes, in one run; scores the int8
# paths on the trained synthetic model; writes docs/performance.md and docs/performance.png.
# About 20-30 minutes on 2 cores.
#   scripts/compare_peers.sh [CONFIG RIG]
set -euo pipefail
cd "$(dirname "$0")/.."
CFG=${1:-models/vedet_v299_1600x640_2frame.json}
RIG=${2:-models/rigs/nuscenes-scene0061.json}
OUT=build/perf
bash scripts/setup.sh
# The peers and the plot (not needed by the tests).
PEER_PKGS=(libxnnpack-dev libpthreadpool-dev python3-matplotlib)
missing=()
for p in "${PEER_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "compare_peers: installing ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq >/dev/null
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
bash scripts/build.sh
mkdir -p "$OUT"
# quiet LOG CMD...: runs a chatty step with its output in build/perf/LOG.log; on failure says
# which step failed and shows the log's end (set -e would otherwise stop the script silently).
quiet() {
  local log="$OUT/$1.log"; shift
  "$@" > "$log" 2>&1 || { echo "compare_peers: failed: $* (end of $log:)" >&2; tail -15 "$log" >&2; exit 1; }
}

# A converted model of the configuration (random weights; speed does not depend on them).
echo "== model" >&2
/usr/bin/python3 tests/reference/make_case.py --config "$CFG" --rig "$RIG" --out "$OUT/case" \
  --seed 5 --no-golden --calib-frames 1 >/dev/null
prev=(); [ -f "$OUT/case/prev_features.npy" ] && prev=(--calib-prev "$OUT/case/calib/prev_features_0.npy" \
  --calib-motion "$OUT/case/calib/motion_0.json")
build/bin/vedet-convert --checkpoint "$OUT/case/checkpoint.pth" --config "$CFG" --rig "$RIG" \
  --calib "$OUT/case/calib/features_0.npy" "${prev[@]}" --calib-method minmax \
  --weight-rounding nearest --out "$OUT/model.vdet" --quiet > "$OUT/convert.txt"

# Peak resident memory of vedet-run on that model (int8, one frame, 2 threads).
run_args=(--model "$OUT/model.vdet" --features "$OUT/case/features.npy" --out "$OUT/dets.json")
[ -f "$OUT/case/prev_features.npy" ] && run_args+=(--prev-features "$OUT/case/prev_features.npy" \
  --motion "$OUT/case/motion.json")
/usr/bin/python3 - "$OUT/rss.json" build/bin/vedet-run "${run_args[@]}" <<'PY'
import json, os, resource, subprocess, sys
load = " ".join(open("/proc/loadavg").read().split()[:3])
subprocess.run(sys.argv[2:], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
json.dump({"vedet_run_int8_max_rss_kib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
           "loadavg_before": load}, open(sys.argv[1], "w"))
PY

echo "== vedet-bench (int8 backends, float path)" >&2
build/bin/vedet-bench --config "$CFG" --rig "$RIG" --model "$OUT/model.vdet" \
  --benchmark_filter='BM_Int8Peak|BM_Int8Gemm/[^s]|BM_Int8Attention/[^s]|BM_Int8AttentionQk8/[^s]|BM_Int8DecoderFrame/[^s]|BM_Int8AddNorm|BM_Int8Conv/[^s]|BM_ImageBackbone|BM_Float' \
  --benchmark_repetitions=3 --benchmark_report_aggregates_only=true \
  --benchmark_out="$OUT/bench.json" --benchmark_out_format=json >/dev/null
# The scalar reference once, on one GEMM and the smallest attention (it is 100x slower).
build/bin/vedet-bench --config "$CFG" --rig "$RIG" \
  --benchmark_filter='BM_Int8Gemm/scalar/s8s8_s8/24000x|BM_Int8Attention/scalar/900x900x' \
  --benchmark_out="$OUT/bench_scalar.json" --benchmark_out_format=json >/dev/null

# GEMM shapes of the decoder (M x K x N) for the peers.
SHAPES=$(/usr/bin/python3 - "$OUT/bench.json" <<'PY'
import json, sys
names = {b["run_name"].split("/")[3] for b in json.load(open(sys.argv[1]))["benchmarks"]
         if b["run_name"].startswith("BM_Int8Gemm/")}
print(" ".join(sorted(names)))
PY
)
echo "== PyTorch fp32 and dynamic int8 Linear: $SHAPES" >&2
: > "$OUT/torch_linear.jsonl"
for t in 1 2; do
  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 bench/peers/torch_linear.py \
    --threads $t --repeats 5 $SHAPES >> "$OUT/torch_linear.jsonl"
done
echo "== XNNPACK qs8 fully-connected" >&2
g++ -O2 -std=c++17 bench/peers/xnnpack_fc.cc -o "$OUT/xnnpack_fc" -lXNNPACK -lpthreadpool
: > "$OUT/xnnpack.jsonl"
for t in 1 2; do "$OUT/xnnpack_fc" --threads $t --repeats 5 $SHAPES >> "$OUT/xnnpack.jsonl"; done
echo "== PyTorch fp32 decoder" >&2
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 tests/reference/bench_torch.py \
  --config "$CFG" --rig "$RIG" --threads 1 2 --repeats 3 --json "$OUT/torch.json" >/dev/null

# ONNX Runtime and OpenVINO (with NNCF) from PyPI, pinned, in a virtual environment under
# build/ (never needed by the build or the tests). Both run a plain torch.onnx.export of the
# PyTorch reference decoder.
VENV=build/peers-venv
PEER_PIP=(onnxruntime==1.32.0 onnx==1.24.0 openvino==2026.5.1 nncf==3.4.0)
[ -x "$VENV/bin/python" ] || /usr/bin/python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --disable-pip-version-check "${PEER_PIP[@]}" >&2
PY="$VENV/bin/python"
# PyTorch 2 from PyPI, in its own environment (its numpy need not suit ONNX Runtime's and
# OpenVINO's). PyPI's x86-64 Linux wheel is the CUDA build: libtorch links the CUDA libraries,
# so `import torch` needs them although nothing here runs on a GPU (the CPU-only wheels are not
# on PyPI). --no-deps installs exactly these: torch, its pure-Python dependencies and the NVIDIA
# libraries it loads, without triton and cuda-bindings (GPU only). 2.14: the newest that
# litert-torch (the PyTorch to LiteRT converter) accepts.
T2VENV=build/torch2-venv
TORCH2_PIP=(torch==2.14.1 numpy==2.4.6 sympy==1.14.0 mpmath==1.3.0 networkx==3.6.1 Jinja2==3.1.6
  MarkupSafe==3.0.4 filelock==4.7.0 typing_extensions==4.12.2 fsspec==2026.9.0
  nvidia-cublas==13.1.1.3 nvidia-cuda-cupti==13.0.85 nvidia-cuda-nvrtc==13.0.88
  nvidia-cuda-runtime==13.0.96 nvidia-cudnn-cu13==9.24.0.43 nvidia-cufft==12.0.0.61
  nvidia-cufile==1.15.1.6 nvidia-curand==10.4.0.35 nvidia-cusparse==12.6.3.3
  nvidia-cusparselt-cu13==0.8.1 nvidia-nccl-cu13==2.30.7 nvidia-nvjitlink==13.5.79
  nvidia-nvshmem-cu13==3.4.5)
[ -x "$T2VENV/bin/python" ] || /usr/bin/python3 -m venv "$T2VENV"
"$T2VENV/bin/pip" install -q --disable-pip-version-check --no-deps "${TORCH2_PIP[@]}" >&2
# LiteRT in the same environment (litert-torch converts from torch itself): the converter,
# the runtime, the quantiser and their dependencies, as pip resolves them next to TORCH2_PIP
# (hence typing_extensions 4.12.2 in TORCH2_PIP: xdsl 0.28 wants < 4.13, pydantic 2.11 >= 4.12.2).
LITERT_PIP=(litert-torch==0.10.0 litert-converter==0.5.0 ai-edge-litert==2.3.0
  ai-edge-quantizer==0.10.0 litert-lm-builder==0.18.1 torchao==0.18.0 xdsl==0.28.0 ordered-set==4.1.0
  absl-py==2.5.1 fire==0.7.1 jax==0.10.2 jaxlib==0.10.2 scipy==1.17.1 jaxtyping==0.3.11
  wadler_lindig==0.1.8 kagglehub==1.0.3 kagglesdk==0.1.40 multipledispatch==1.0.0 pillow==13.0.0
  rich==15.0.0 safetensors==0.8.0 sentencepiece==0.2.3 tabulate==0.10.0 transformers==5.27.1
  tokenizers==0.23.3 huggingface_hub==2.8.0 hf-xet==1.8.2 kernels==0.19.3 certifi==2026.10.19.post1
  immutabledict==4.2.1 markdown-it-py==4.4.0 mdurl==0.1.2 ml_dtypes==0.7.0 packaging==26.4
  Pygments==2.21.1 PyYAML==6.0.5 regex==2026.12.10 tqdm==4.70.2 backports.strenum==1.2.8
  flatbuffers==26.12.11 lark==1.3.1 opt_einsum==3.4.0 protobuf==7.37.1 requests==2.34.2
  urllib3==2.8.1 idna==3.22 charset-normalizer==3.5.3 termcolor==3.4.0 tomli==2.5.0 tomlkit==0.15.3
  typer==0.29.5 click==8.5.1 shellingham==1.5.4 annotated-doc==0.0.7 httpx2==2.18.2
  httpcore2==2.18.2 h11==0.16.0 anyio==4.14.2 truststore==0.10.5 pydantic==2.11.10
  pydantic_core==2.33.2 annotated-types==0.8.0 typing-inspection==0.4.2)
"$T2VENV/bin/pip" install -q --disable-pip-version-check --no-deps "${LITERT_PIP[@]}" >&2
T2PY="$T2VENV/bin/python"
echo "== ONNX Runtime: the exported decoder, fp32 and its own int8 (quantize_static)" >&2
cprev=(); [ -f "$OUT/case/prev_features.npy" ] && cprev=(--prev-features "$OUT/case/prev_features.npy" \
  --motion "$OUT/case/motion.json" --calib-prev "$OUT/case/calib/prev_features_0.npy" \
  --calib-motion "$OUT/case/calib/motion_0.json")
/usr/bin/python3 bench/peers/onnx_export.py --config "$CFG" --rig "$RIG" \
  --checkpoint "$OUT/case/checkpoint.pth" --features "$OUT/case/features.npy" \
  --calib "$OUT/case/calib/features_0.npy" "${cprev[@]}" --out "$OUT/onnx" >/dev/null
# int8 as ONNX Runtime documents it (QDQ, per-channel int8 weights, MinMax), with only MatMul
# and Gemm quantised: quantising every operator type takes the attention mask's -inf into a
# quantised tensor (on the trained model below: mAP 0).
quiet ort_quantize "$PY" bench/peers/ort_quantize.py --model "$OUT/onnx/decoder.onnx" --calib "$OUT/onnx"/calib_*.npz \
  --out "$OUT/onnx/decoder_int8.onnx" --ops MatMul Gemm
"$PY" bench/peers/ort_decoder.py --dir "$OUT/onnx" --threads 1 2 --repeats 3 --label fp32 > "$OUT/peers.jsonl"
"$PY" bench/peers/ort_decoder.py --dir "$OUT/onnx" --threads 1 2 --repeats 3 \
  --model decoder_int8.onnx --label "int8 (QDQ, MatMul/Gemm)" >> "$OUT/peers.jsonl"
echo "== OpenVINO: the exported decoder, fp32 and NNCF int8" >&2
quiet ov_quantize "$PY" bench/peers/ov_decoder.py quantize --dir "$OUT/onnx" --out decoder_ov_int8.xml
"$PY" bench/peers/ov_decoder.py time --dir "$OUT/onnx" --model decoder.onnx --label fp32 \
  --threads 1 2 --repeats 3 >> "$OUT/peers.jsonl"
"$PY" bench/peers/ov_decoder.py time --dir "$OUT/onnx" --model decoder_ov_int8.xml \
  --label "int8 (NNCF)" --threads 1 2 --repeats 3 >> "$OUT/peers.jsonl"
echo "== PyTorch 2: the reference decoder, fp32 (attention through SDPA) and dynamic int8" >&2
"$T2PY" bench/peers/torch2_decoder.py --dir "$OUT/onnx" --config "$CFG" \
  --checkpoint "$OUT/case/checkpoint.pth" --threads 1 2 --repeats 3 >> "$OUT/peers.jsonl"
echo "== LiteRT: the reference decoder through litert-torch, fp32 and dynamic int8, XNNPACK" >&2
quiet litert_convert "$T2PY" bench/peers/litert_decoder.py convert --dir "$OUT/onnx" --config "$CFG" \
  --checkpoint "$OUT/case/checkpoint.pth"
"$T2PY" bench/peers/litert_decoder.py time --dir "$OUT/onnx" --threads 1 2 --repeats 3 >> "$OUT/peers.jsonl"

echo "== accuracy of the int8 paths on the trained synthetic model" >&2
S=models/synthetic
/usr/bin/python3 tests/e2e/synthetic_eval.py --bin build/bin --work "$OUT/syn-eval" \
  --min-float-map 0.30 --max-int8-map-drop 0.002 --min-sqnr 28 --min-matched 0.95 >/dev/null
/usr/bin/python3 bench/peers/onnx_export.py --config $S/vedet_synthetic.json --rig $S/rig.json \
  --checkpoint $S/checkpoint.pth --features $S/val/features/syn0001000.npy \
  $(/usr/bin/python3 -c 'import sys; sys.path.insert(0, sys.argv[1]); import layout; print(" ".join(layout.past_args(sys.argv[2])))' \
    $S $S/val/features/syn0001000.npy) \
  $(/usr/bin/python3 -c 'import sys; sys.path.insert(0, sys.argv[1]); import layout; print(" ".join(layout.calib_args(sys.argv[2])))' \
    $S $S/calib) --frames $S/val/features/*.npy --out "$OUT/onnx_syn" >/dev/null
quiet ort_quantize_syn_all "$PY" bench/peers/ort_quantize.py --model "$OUT/onnx_syn/decoder.onnx" --calib "$OUT/onnx_syn"/calib_*.npz \
  --out "$OUT/onnx_syn/decoder_int8_all.onnx"
quiet ort_quantize_syn_matmul "$PY" bench/peers/ort_quantize.py --model "$OUT/onnx_syn/decoder.onnx" --calib "$OUT/onnx_syn"/calib_*.npz \
  --out "$OUT/onnx_syn/decoder_int8_matmul.onnx" --ops MatMul Gemm
for v in "decoder.onnx fp32" "decoder_int8_all.onnx int8_all" "decoder_int8_matmul.onnx int8_matmul"; do
  set -- $v
  "$PY" bench/peers/ort_decoder.py --dir "$OUT/onnx_syn" --model "$1" --label "$2" --run-frames >/dev/null
done
quiet ov_quantize_syn "$PY" bench/peers/ov_decoder.py quantize --dir "$OUT/onnx_syn" --out decoder_ov_int8.xml
"$PY" bench/peers/ov_decoder.py run-frames --dir "$OUT/onnx_syn" --model decoder.onnx --label ov_fp32 >/dev/null
"$PY" bench/peers/ov_decoder.py run-frames --dir "$OUT/onnx_syn" --model decoder_ov_int8.xml \
  --label ov_int8 >/dev/null
"$T2PY" bench/peers/torch2_decoder.py --dir "$OUT/onnx_syn" --config $S/vedet_synthetic.json \
  --checkpoint $S/checkpoint.pth --variants int8 --run-frames --label torch2_int8 >/dev/null
quiet litert_convert_syn "$T2PY" bench/peers/litert_decoder.py convert --dir "$OUT/onnx_syn" --config $S/vedet_synthetic.json \
  --checkpoint $S/checkpoint.pth
for v in fp32 int8; do
  "$T2PY" bench/peers/litert_decoder.py run-frames --dir "$OUT/onnx_syn" --variant $v --label litert_$v >/dev/null
done
/usr/bin/python3 bench/peers/peer_accuracy.py --dir "$OUT/onnx_syn" \
  --labels fp32 int8_all int8_matmul ov_fp32 ov_int8 torch2_int8 litert_fp32 litert_int8 --bin build/bin \
  --json "$OUT/peer_accuracy.json" >/dev/null
ORT_VERSION=$("$PY" -c 'import onnxruntime; print(onnxruntime.__version__)')
OV_VERSION=$("$PY" -c 'import openvino, nncf; print(openvino.__version__.split("-")[0], "/ NNCF", nncf.__version__)')
TORCH2_VERSION=$("$T2PY" -c 'import torch; print(torch.__version__.split("+")[0])')
LITERT_VERSION=$("$T2PY" -c 'from importlib.metadata import version as v
print(v("ai-edge-litert"), "/ litert-torch", v("litert-torch"), "/ ai-edge-quantizer", v("ai-edge-quantizer"))')
echo "== ARM estimates: the aarch64 kernels' hot loops through llvm-mca" >&2
/usr/bin/python3 scripts/arm_mca.py --json "$OUT/arm_mca.json"

/usr/bin/python3 scripts/perf_report.py --out docs/performance.md --plot docs/performance.png \
  --bench "$OUT/bench.json" --bench-scalar "$OUT/bench_scalar.json" --torch "$OUT/torch.json" \
  --torch-linear "$OUT/torch_linear.jsonl" --xnnpack "$OUT/xnnpack.jsonl" --rss "$OUT/rss.json" \
  --convert "$OUT/convert.txt" --checkpoint "$OUT/case/checkpoint.pth" --model "$OUT/model.vdet" \
  --peers "$OUT/peers.jsonl" --peer-accuracy "$OUT/peer_accuracy.json" \
  --vedet-accuracy "$OUT/syn-eval/summary.json" --ort-version "$ORT_VERSION" --ov-version "$OV_VERSION" \
  --torch2-version "$TORCH2_VERSION" --litert-version "$LITERT_VERSION" \
  --arm-mca "$OUT/arm_mca.json" --command "scripts/compare_peers.sh $CFG $RIG"
echo "wrote docs/performance.md and docs/performance.png"
