"""torchrun data parallelism on CPU (gloo): ranks that start from different weights end equal."""
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = """
import json, os, sys
sys.path[:0] = [{root!r}, {tests!r}]
import torch
torch.set_num_threads(1)
from conftest import synthetic_clip, tiny_model
from engine.learning.training import TrainConfig, Trainer, setup_distributed
setup_distributed()
rank = int(os.environ["RANK"])
torch.manual_seed(100 + rank)  # each rank builds different initial weights
model = tiny_model(styles=("a",), with_head=False)
before = sum(float(p.detach().double().sum()) for p in model.face.parameters())
clips = [synthetic_clip(seconds=2.0, seed=s) for s in range(2)]
cfg = TrainConfig(steps=3, batch=4, augment=0.0, log_every=3, save_every=100)
Trainer(model, clips, clips, cfg, os.path.join({out!r}, f"model{{rank}}"), log=lambda line: None).run()
after = [float(p.detach().double().sum()) for p in model.face.parameters()]
json.dump({{"before": before, "after": after}}, open(os.path.join({out!r}, f"rank{{rank}}.json"), "w"))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_ranks_train_the_same_weights(tmp_path):
    script = tmp_path / "job.py"
    script.write_text(SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests" / "engine"), out=str(tmp_path)))
    subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                    "--master_port", str(_free_port()), str(script)], check=True, timeout=300,
                   capture_output=True)
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert ranks[0]["before"] != ranks[1]["before"]
    assert ranks[0]["after"] == ranks[1]["after"]  # rank 0's start, the same averaged steps
