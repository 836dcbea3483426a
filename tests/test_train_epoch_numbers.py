"""One epoch count for everything a user reads (bar, log lines, log records, end table), from 1; a run whose
validations never score above AP 0 says so instead of naming a best epoch."""
from __future__ import annotations

import json
import logging
import re

from pifhands.training.trainer import Trainer
from tests.test_train import tiny_config, toy_records


def test_a_run_stopped_inside_an_epoch_names_that_epoch_everywhere(tmp_path, caplog):
    conf = tiny_config(epochs=5, max_steps=3, val_every=1)  # 2 steps per epoch: it stops in epoch 2
    trainer = Trainer(conf, tmp_path, toy_records(4), progress=False,
                      validate_fn=lambda net: {"AP": 0.0, "AR": 0.0, "val_loss": 1.0})
    with caplog.at_level(logging.INFO, logger="pifhands.training.trainer"):
        trainer.run()
    logged = [int(m.group(1)) for r in caplog.records if (m := re.match(r"epoch (\d+) step 3:", r.getMessage()))]
    assert logged == [2]
    rows = dict(trainer.summary())
    assert rows["epochs"] == "2/5"
    records = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in records if r.get("type") == "val" and r["step"] == 3] == [2]
    assert rows["best AP"].startswith("none above 0 yet")

