- from_iteration: 1718
  checkpoint: model_1717.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 2051
  checkpoint: model_2050.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
