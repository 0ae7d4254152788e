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
- from_iteration: 2459
  checkpoint: model_2458.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 3214
  checkpoint: model_3213.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 4699
  checkpoint: model_4698.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 5924
  checkpoint: model_5923.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 7148
  checkpoint: model_7147.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 8656
  checkpoint: model_8655.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
- from_iteration: 10097
  checkpoint: model_10096.pt
  overrides:
    task: pose_tracking
    agent.save_interval: 25
  run_config: true
