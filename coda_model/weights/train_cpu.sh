#!/usr/bin/env bash
# Build the CPU training set and train all six CODA stages on it, resumably.
# Every step resumes: the generator skips finished scenes, each stage resumes from RUN/STAGE.
#   bash coda_model/weights/train_cpu.sh [DATA_DIR] [RUN_DIR]
# Env: N_SCENES (120), S_VAE (400), S_OCC (400), S_SHAPE (300), S_ID (300), JOBS (2: the
# occupancy chain and the shape/identity chain train side by side, one torch thread each).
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
# build the target cache once, before the chains share it
train vae-occ "${S_VAE:-400}"
chain_occ() { train occ "${S_OCC:-400}"; }
chain_fine() { train vae-shape "${S_VAE:-400}"; train vae-id "${S_VAE:-300}";
               train shape "${S_SHAPE:-300}"; train id "${S_ID:-300}"; }
if [ "${JOBS:-2}" -gt 1 ]; then
    chain_occ > "$RUN/occ.log" 2>&1 & pid=$!
    chain_fine
    wait $pid
else
    chain_occ; chain_fine
fi
