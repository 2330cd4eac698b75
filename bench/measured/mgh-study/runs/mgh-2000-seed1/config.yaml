gamma: 0.98
tau: 0.01
actor_lr: 0.0001
critic_lr: 0.001
batch_size: 256
hidden:
- 256
- 256
exploration_noise: 0.2
random_action_prob: 0.2
action_l2: 1.0
bc_weight: 2.0
dataset: /work/rq3/work/data-2000
output: /work/runs/nofilter/mgh-seed1
variant: mgh
world_model: /work/rq3/work/gan-2000
real_samples: 10000
offline: false
offline_rounds: 100
max_steps: 100
her_strategy: future
her_k: 4
updates_per_episode: 40
pretrain_updates: 1000
pretrain_q_filter: false
encoder_epochs: 8
encoder_features: 64
model_rollouts: 32
horizon: 3
gan_updates: 1
gan_batch: 64
eval_every: 1000
eval_episodes: 20
success_threshold: 0.9
keep_best: true
q_filter: false
seed: 1
threads: 1
provenance:
  dataset_hash: 37cc4204234c973e
  git_revision: ee0fdf7
  dataset_transitions: 1997
  world_model_fidelity:
    model: gan
    pairs: 253
    homography:
      pairs: 253
      scored: 249
      generated_failed: 0
      real_unscorable: 4
      error_mean: 0.36449957522503
      error_std: 0.20364561694871916
      similarity_mean: 0.63550042477497
      inliers_real_median: 35.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    homography_error: 0.36449957522503
    psnr: 16.267589824209487
    ssim: 0.6035853314961309
    state_rmse: 0.31155428290367126
    action_zeroed_homography:
      pairs: 253
      scored: 247
      generated_failed: 2
      real_unscorable: 4
      error_mean: 0.8049911348163109
      error_std: 0.24237848404948795
      similarity_mean: 0.1950088651836891
      inliers_real_median: 35.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    action_zeroed_homography_error: 0.8049911348163109
    action_zeroed_psnr: 11.682870077258071
    action_zeroed_ssim: 0.29778406283660686
    action_zeroed_state_rmse: 0.43376249074935913
    drift:
    - horizon: 1
      psnr: 16.40408000135305
      state_rmse: 0.3160121440887451
    - horizon: 2
      psnr: 13.826575860516623
      state_rmse: 0.3514697849750519
    - horizon: 3
      psnr: 12.107463608480687
      state_rmse: 0.36088719964027405
    - horizon: 4
      psnr: 11.2613976928197
      state_rmse: 0.38984376192092896
    - horizon: 5
      psnr: 10.590852124452457
      state_rmse: 0.4003045856952667
