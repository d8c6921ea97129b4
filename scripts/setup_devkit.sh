#!/usr/bin/env bash
# Installs the nuScenes devkit (pinned) into build/devkit-venv, for the test that loads the
# submissions vedet-run writes with the devkit's own reader (tests/nuscenes). Never needed by
# the build; the test skips, saying so, when this has not been run.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=build/devkit-venv
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import nuscenes.eval.detection.data_classes" 2>/dev/null; then
  echo "setup_devkit: $venv is ready"
  exit 0
fi
mkdir -p build
/usr/bin/python3 -m venv "$venv"
# The devkit's own pins ask for a matplotlib that has no wheel for this Python: its
# dependencies are installed here at versions that have wheels, then the devkit without them.
"$venv/bin/pip" install --quiet numpy==1.26.4 matplotlib==3.8.4 pyquaternion==0.9.9 \
  opencv-python-headless==4.9.0.80 scikit-learn==1.9.1 scipy==1.17.1 tqdm==4.70.2 \
  cachetools==8.0.5 Shapely==2.0.6 descartes==1.1.0 fire==0.7.0 pycocotools==2.0.8
"$venv/bin/pip" install --quiet --no-deps nuscenes-devkit==1.1.11
"$venv/bin/python" -c "import nuscenes.eval.detection.data_classes" 
echo "setup_devkit: nuscenes-devkit 1.1.11 in $venv"
