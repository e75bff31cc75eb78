#!/usr/bin/env bash
# Prints the manifest lines of the hearing corpus (fixtures/manifest.tsv, the part after its
# "hearing corpus" comment) from the installed Debian packages of scripts/setup.sh. Run it
# again when a package changes, and replace those lines with its output.
set -euo pipefail

line() { # destination source-path conversion
  printf '%s\tdeb:%s\t%s\t%s\n' "$1" "$2" "$(sha256sum "$2" | cut -d' ' -f1)" "$3"
}

# Real human speech: telephone prompts, 8 kHz, five speakers in four languages. Sentences of
# 1.5 s or more (16-bit mono: 16 000 bytes a second), the first 16 of each speaker by name.
for voice in en_US_f_Allison es_MX_f_Allison fr_CA_f_June it_IT_f_Menardi it_IT_m_Carlo \
  ru_RU_f_IvrvoiceRU; do
  find "/usr/share/asterisk/sounds/$voice" -maxdepth 1 -name '*.wav' -size +24k | sort | sed -n '1,16p' |
    while read -r f; do line "corpus/speech/${voice}-$(basename "$f")" "$f" wav16k; done
done

# Non-speech: desktop, phone and game sounds, instrument notes and chords, percussion, music,
# effects. Not the single-cycle waveforms of lmms (clicks of a few ms), nor anything with a
# human voice in it (choirs, crowds, breath, spoken prompts, giggles), nor what ffmpeg cannot
# decode (five lmms files are Ogg data under a WAV header).
voiced='chorus0|rave_choir|raving_crowd|breath0|areyousure|youcannot|giggle|tuxok'
{
  find /usr/share/lmms/samples -mindepth 2 -type f \( -name '*.ogg' -o -name '*.wav' -o -name '*.flac' \) \
    -not -path '*/shapes/*' -not -path '*/waveforms/*'
  find /usr/share/sounds/sound-icons /usr/share/tuxpaint/sounds /usr/share/games/frozen-bubble/snd \
    /usr/share/sounds/deepin/stereo /usr/share/sounds/Yaru/stereo /usr/share/asterisk/moh \
    -type f \( -name '*.ogg' -o -name '*.oga' -o -name '*.wav' \)
  find /usr/share/sounds -maxdepth 1 -name 'Oxygen-*.ogg'
} | grep -Ev "$voiced" | sort | while read -r f; do
  codec=$(ffprobe -v error -select_streams a:0 -show_entries stream=codec_name -of csv=p=0 "$f")
  [ "$codec" = unknown ] && continue
  case "$f" in
    /usr/share/lmms/*) source=lmms ;;
    /usr/share/sounds/sound-icons/*) source=sound-icons ;;
    /usr/share/tuxpaint/*) source=tuxpaint ;;
    /usr/share/games/frozen-bubble/*) source=frozen-bubble ;;
    /usr/share/sounds/deepin/*) source=deepin ;;
    /usr/share/sounds/Yaru/*) source=yaru ;;
    /usr/share/asterisk/moh/*) source=moh ;;
    *) source=oxygen ;;
  esac
  name=$(basename "$f"); name=${name%.*}; name=${name//!/}
  line "corpus/nonspeech/${source}-${name}.wav" "$f" wav16k-10s
done
