# Windows of the paper-size Maze dataset: 125 expert + 125 random-play episodes of ~30 s at
# 40 Hz on the redesigned Maze, driver speeds up to the joint-velocity limits (preset `paper`,
# tactic.data.presets.paper_preset). Collect in the background (resumable: rerun the command):
#   tactic collect --task maze --preset paper --workers 8 --out data/maze
# check that its actions and contacts cover the planner's candidates:
#   tactic data coverage data/maze --states 200 --plot runs/maze_coverage.png --out runs/maze_coverage.json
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
