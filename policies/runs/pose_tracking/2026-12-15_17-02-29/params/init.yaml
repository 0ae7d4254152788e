init_policy: /work/main/policies/pose_tracking_alma.pt
critic_warmup: 50
