#!/usr/bin/env bash
# Build the CPU training set and train all six CODA stages on it, resumably.
# Every step resumes: the generator skips finished scenes, each stage resumes from OUT/STAGE.
#   bash coda_model/weights/train_cpu.sh [DATA_DIR] [RUN_DIR]
set -euo pipefail
DATA=${1:-data/synth_train}
RUN=${2:-runs/cpu}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_WAIT_POLICY=PASSIVE
# held-out object families stay out of training (--split train; see real2sim/synth/splits.py)
real2sim synth --layout mixed --n ${N_SCENES:-120} --views 2 --resolution 320x240 --seed 1000 \
    --split train --out "$DATA"
for spec in vae-occ:${S_VAE:-400} vae-shape:${S_VAE:-400} vae-id:${S_VAE:-300} \
            occ:${S_FLOW:-400} shape:${S_FLOW:-300} id:${S_FLOW:-300}; do
    stage=${spec%%:*}; steps=${spec##*:}
    real2sim train --stage "$stage" --config cpu --data "$DATA" --out "$RUN" --steps "$steps" --threads 1
done
