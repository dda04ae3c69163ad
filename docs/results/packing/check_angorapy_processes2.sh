cd /work/main
export MUJOCO_GL=egl
rm -rf ${D:-/tmp/angc}
T="examples/train.py ppo=angorapy variant=evad form.bonus_norm=running_std cycles=2 eval_every=2 eval_episodes=8 progress=false logger=none seed=1000 seeds=4"
nice .venv/bin/python $T env.num_threads=2 hydra.run.dir=${D:-/tmp/angc}/one > ${D:-/tmp/angc}_one.log 2>&1
nice .venv/bin/python $T processes=2 env.num_threads=1 hydra.run.dir=${D:-/tmp/angc}/two > ${D:-/tmp/angc}_two.log 2>&1
.venv/bin/python - <<'PY'
import torch
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.records.files import load_checkpoint
ok = True
for s in range(1000, 1004):
    a = read_metrics(f"${D:-/tmp/angc}/one/seed={s}/metrics.csv"); b = read_metrics(f"${D:-/tmp/angc}/two/seed={s}/metrics.csv")
    for r, q in zip(a, b, strict=True):
        for k in r:
            if k.startswith("time_") or k in ("fps", "wall_time"): continue
            x, y = r[k], q[k]
            if not (x == y or (x != x and y != y)): ok = False; print(s, k, x, y)
    A = load_checkpoint(f"${D:-/tmp/angc}/one/seed={s}/checkpoints/last.pt")["loss"]; B = load_checkpoint(f"${D:-/tmp/angc}/two/seed={s}/checkpoints/last.pt")["loss"]
    ok &= all(torch.equal(A[k], B[k]) for k in A)
print("angorapy evad 4 seeds, one process vs 2 processes (2+2), 2 cycles: bitwise" if ok else "DIFFERENT")
PY
