#!/usr/bin/env bash
# Reproduces the Taylor-impact table of docs/validation.md: scenes/taylor_copper.ron at three
# resolutions (36, 54 and 71 particle layers along the bar) and the three horizons of thesis
# table 5.2. Each run's summary.json lands in out/taylor_study/<layers>_<m>/; the table is
# printed as Markdown at the end. The 71-layer rows take minutes each on two cores.
#   usage: scripts/taylor_study.sh [threads] [layers...]     (default: 2 threads; 36 54 71)
set -euo pipefail
cd "$(dirname "$0")/.."
threads=${1:-2}
shift || true
layers=("${@:-36 54 71}")
cargo build --release --quiet
for n in ${layers[@]}; do
    dx=$(python3 -c "print(0.0324 / $n)")
    for m in 3.1 3.6 4.0; do
        out="out/taylor_study/${n}_${m}"
        mkdir -p out/taylor_study
        ./target/release/perimpact run scenes/taylor_copper.ron --out "$out" --threads "$threads" \
            --set bodies.bar.spacing="$dx" --set bodies.bar.horizon_factor="$m" --set output.frame_interval=20e-6 \
            > "$out.log" 2>&1 || { echo "run $out failed, see $out.log" >&2; exit 1; }
    done
done
python3 - "$threads" ${layers[@]} <<'PY'
import json, sys
threads, layers = sys.argv[1], sys.argv[2:]
print("| layers | dx (mm) | delta | particles | directed bonds | steps | wall (s) | threads | final length (mm) | max radius (mm) | max eff. plastic strain | energy balance |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for n in layers:
    for m in ["3.1", "3.6", "4.0"]:
        s = json.load(open(f"out/taylor_study/{n}_{m}/summary.json"))
        p, b = s["probes"], s["bodies"][0]
        print(f"| {n} | {1e3*b['spacing']:.3f} | {m} dx | {s['particles']} | {s['bonds']} | {s['steps']} | {s['wall_seconds']:.1f} | {s['threads']} "
              f"| {1e3*p['length']:.2f} | {1e3*p['radius']:.2f} | {p['max_plastic_strain']:.2f} | {s['energy']['balance_error']:.1e} |")
PY
