#!/usr/bin/env bash
# Installs the Debian packages avatar builds and runs with (only the missing ones), then fetches
# the fixtures. Idempotent: a second run installs and downloads nothing.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  pkg-config clang libclang-dev        # bindgen for the opencv crate
  libopencv-dev opencv-data            # OpenCV 4.6 (dnn, objdetect, videoio) and its Haar cascades
  libasound2-dev                       # ALSA capture and playback
  libopus-dev                          # Opus, the remote station's sound both ways
  alsa-utils sound-theme-freedesktop   # real speech and non-speech sounds (fixtures)
  espeak-ng                            # synthetic voices (fixtures)
  facedetect                           # a face photo (fixtures)
  ffmpeg                               # fixture conversion, and video files for CameraCapture
  nasm                                 # openh264's vectorised assembly (built from source)
  # The hearing corpus (scripts/corpus-manifest.sh): telephone prompts of five speakers, and
  # desktop, game, instrument and music recordings.
  asterisk-core-sounds-en-wav asterisk-core-sounds-es-wav asterisk-core-sounds-fr-wav
  asterisk-core-sounds-it-wav asterisk-prompt-it-menardi-wav asterisk-core-sounds-ru-wav
  asterisk-moh-opsound-wav
  lmms-common sound-icons tuxpaint-data frozen-bubble-data deepin-sound-theme
  yaru-theme-sound oxygen-sounds
  chromium                             # the remote station's page in a real browser (tests)
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "setup: installing ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
# Playwright drives Debian's chromium in the browser test (tests/browser/station.py).
if ! python3 -c "import playwright" 2>/dev/null; then
  echo "setup: installing playwright (PyPI)"
  python3 -m pip install --quiet --disable-pip-version-check playwright==1.66.0
fi
bash scripts/fetch-fixtures.sh
