# Windows of the paper-size Maze dataset (125 expert + 125 random-play episodes of ~30 s):
#   tactic collect --task maze --preset paper --workers 8 --out data/maze
#   tactic fit --config configs/maze/world_model.yaml --config configs/data/maze_paper.yaml
data:
  class_path: tactic.data.EpisodeDataModule
  init_args:
    root: data/maze
    context: 3          # L
    horizon: 8          # H
    batch_size: 32      # B
    val_fraction: 0.1
    images: true
    stride: 1
    num_workers: 4
    seed: 0
