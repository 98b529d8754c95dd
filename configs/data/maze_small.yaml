# Windows of the `small` Maze dataset (collected by scripts/collect_maze_small.sh).
# A partial LightningCLI config: combine it with a model config, e.g.
#   tactic fit --config configs/maze/world_model_cpu.yaml --config configs/data/maze_small.yaml
# Statistics and shapes are read from the dataset (data.stats, data.image_size) and linked
# into the model by tactic.cli.fit; nothing dataset-specific is copied here.
data:
  class_path: tactic.data.EpisodeDataModule
  init_args:
    root: data/maze_small
    context: 3          # L
    horizon: 8          # H
    batch_size: 32      # B
    val_fraction: 0.1
    images: true
    stride: 1
    num_workers: 1
    seed: 0
