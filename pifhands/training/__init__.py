"""Training: recipes and their typed views, the records a run reads, augmentation, the torch
dataset and sampler, the training loop, its log and its figures.

    >>> from pifhands.training.recipe import load_recipe
    >>> load_recipe("hand")["model"]
    'hand'

`pifhands train` is the usual way in; from code: `training.records.dataset_records(config, split)`
→ `training.trainer.prepare_process(config)` → `training.run.train_networks(Trainer(config, out_dir,
train, val), train)` (the scene network, then the hand zoom network, within the run's plan,
`training.plan.RunPlan`). A run folder holds `last.pt` (to resume) and `model.pt` (to predict).
"""
