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
dataset: /work/rq3/work/data-8000
output: /work/rq3/mgh-study/runs/mgh-8000-seed0
variant: mgh
world_model: /work/rq3/work/gan-8000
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
seed: 0
threads: 1
provenance:
  dataset_hash: f09b302ab5d57553
  git_revision: 75ed5e2
  dataset_transitions: 7997
  world_model_fidelity:
    model: gan
    pairs: 256
    homography:
      pairs: 256
      scored: 256
      generated_failed: 0
      real_unscorable: 0
      error_mean: 0.1606415109288007
      error_std: 0.10294175315025891
      similarity_mean: 0.8393584890711994
      inliers_real_median: 40.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    homography_error: 0.1606415109288007
    psnr: 20.542489026321828
    ssim: 0.7870192496508169
    state_rmse: 0.1418466418981552
    action_zeroed_homography:
      pairs: 256
      scored: 256
      generated_failed: 0
      real_unscorable: 0
      error_mean: 0.7695646490742949
      error_std: 0.24420731591671316
      similarity_mean: 0.2304353509257051
      inliers_real_median: 40.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    action_zeroed_homography_error: 0.7695646490742949
    action_zeroed_psnr: 12.306483872715791
    action_zeroed_ssim: 0.3164590480684377
    action_zeroed_state_rmse: 0.34984245896339417
    drift:
    - horizon: 1
      psnr: 20.59572707826047
      state_rmse: 0.1348903775215149
    - horizon: 2
      psnr: 16.58424618523436
      state_rmse: 0.15228134393692017
    - horizon: 3
      psnr: 14.298892683691406
      state_rmse: 0.14390124380588531
    - horizon: 4
      psnr: 12.87974585402685
      state_rmse: 0.15905523300170898
    - horizon: 5
      psnr: 11.946295865435799
      state_rmse: 0.17654861509799957
