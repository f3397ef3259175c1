#!/usr/bin/env bash
# Build the CPU training set and train all six CODA stages on it, resumably.
# Every step resumes: the generator skips finished scenes, each stage resumes from RUN/STAGE.
#   bash coda_model/weights/train_cpu.sh [DATA_DIR] [RUN_DIR]   (then exports to $EXPORT)
# Env: EXPORT (coda_model/weights/cpu; empty: no export), N_SCENES (120), S_VAE (400/400/300),
# S_OCC (1000), S_SHAPE (400), S_ID (300), JOBS (2: two flow chains side by side, 1 thread each).
set -euo pipefail
DATA=${1:-data/synth_train}
RUN=${2:-runs/cpu}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_WAIT_POLICY=PASSIVE
# held-out object families stay out of training (--split train; see real2sim/synth/splits.py)
real2sim synth --layout mixed --n ${N_SCENES:-120} --views 2 --resolution 320x240 --seed 1000 \
    --split train --out "$DATA"
train() {  # train STAGE STEPS
    real2sim train --stage "$1" --config cpu --data "$DATA" --out "$RUN" --steps "$2" \
        --threads 1 --cache-workers "${JOBS:-2}"
}
# the autoencoders first (minutes; the first also builds the target cache the others share)
train vae-occ "${S_VAE:-400}"
train vae-shape "${S_VAE:-400}"
train vae-id "${S_VAE:-300}"
# then the flows: occupancy + identity on one core, shape (the slowest) on the other
chain_a() { train occ "${S_OCC:-1000}"; train id "${S_ID:-300}"; }
chain_b() { train shape "${S_SHAPE:-400}"; }
if [ "${JOBS:-2}" -gt 1 ]; then
    chain_a > "$RUN/chain_a.log" 2>&1 & pid=$!
    chain_b
    wait $pid
else
    chain_a; chain_b
fi
# ship: the EMA weights of every stage, hashed, into EXPORT (default: the backend's default run)
EXPORT=${EXPORT-coda_model/weights/cpu}
if [ -n "$EXPORT" ]; then
    real2sim export --run "$RUN" --out "$EXPORT"
fi
