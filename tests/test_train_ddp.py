"""`fact train --ddp` under torchrun: two CPU processes give the weights one process gives with the same global
batch; the global batch's shares."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from test_shards import write_toy_shards
from test_train import SCENES, TINY
from torch.utils.data import SequentialSampler

from fact.errors import FactError
from fact.learn.distributed import GlobalBatchShares
from fact.learn.train import load_config, train


def test_the_processes_shares_make_up_each_global_batch():
    order = SequentialSampler(range(23))
    shares = [list(GlobalBatchShares(order, 8, rank, 3)) for rank in range(3)]
    assert [len(s) for s in shares] == [3, 3, 3] == [len(GlobalBatchShares(order, 8, r, 3)) for r in range(3)]
    for step in range(3):  # 8, 8 and the last 7: each step's shares are one process's batch, in order
        batch = sum((shares[r][step] for r in range(3)), [])
        assert batch == list(range(8 * step, min(8 * step + 8, 23)))
    assert shares[0][0] == [0, 1, 2] and shares[2][2] == [21, 22]
    assert len(list(GlobalBatchShares(SequentialSampler(range(17)), 8, 0, 2))) == 2  # a last batch of 1: left out
    with pytest.raises(FactError, match="smaller than"):
        GlobalBatchShares(order, 2, 0, 3)


@pytest.mark.slow
def test_two_processes_train_the_weights_one_process_trains(tmp_path):
    data = write_toy_shards(tmp_path / "toy", n=64, n_points=128, classes=(0, 0, 0, 4))
    # 48 training samples in global batches of 24: two optimiser steps; unequal class weights (a process's share
    # has other weights than its batch), augmentation, batch norms
    cfg = dict(data=[str(data)], model="small", model_overrides=TINY, batch_size=24, lr=1e-2, epochs=1,
               balance="weights", augment=True, threads=1, progress=False, **SCENES)  # fmt: skip
    train(load_config(out=tmp_path / "one", **cfg))
    (tmp_path / "ddp.yaml").write_text(yaml.safe_dump({**cfg, "out": str(tmp_path / "two")}))
    fact = Path(sys.executable).with_name("fact")
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                          str(fact), "train", str(tmp_path / "ddp.yaml"), "--ddp"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.count("best validation score") == 1  # the first process reports
    one = torch.load(tmp_path / "one" / "last.pt", weights_only=True)
    two = torch.load(tmp_path / "two" / "last.pt", weights_only=True)
    assert one["optimizer"]["state"][0]["step"] == two["optimizer"]["state"][0]["step"] == 2
    # Adam divides each gradient by its own size, so where a gradient is ~0 (a bias before a batch norm) the
    # float rounding of the two sums becomes up to a few % of a step (lr 1e-2); a wrong normaliser or
    # per-process batch norms move a third of all entries by more than 1e-3
    diff = torch.cat([(two["model"][k] - v).abs().flatten() for k, v in one["model"].items() if v.is_floating_point()])
    assert float(diff.max()) < 3e-4 and float(diff.median()) < 1e-7 and float((diff > 1e-5).float().mean()) < 0.005
    losses = [json.loads((tmp_path / r / "metrics.jsonl").read_text())["train_loss"] for r in ("one", "two")]
    assert losses[1] == pytest.approx(losses[0], rel=1e-5)
    # the comparison can tell: one process with half the batch (each process's share alone) ends elsewhere
    train(load_config(out=tmp_path / "half", **{**cfg, "batch_size": 12}))
    half = torch.load(tmp_path / "half" / "last.pt", weights_only=True)["model"]
    assert max(float((half[k] - v).abs().max()) for k, v in one["model"].items() if v.is_floating_point()) > 1e-3
    assert (tmp_path / "two" / "model.pt").exists()
