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
dataset: /work/rq3/work/data-5000
output: /work/runs/study-5k/runs/mgh-5000-seed2
variant: mgh
world_model: /work/rq3/work/gan-5000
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
seed: 2
threads: 1
provenance:
  dataset_hash: 1292c057721d37dc
  git_revision: 820ee61
  dataset_transitions: 4980
  world_model_fidelity:
    model: gan
    pairs: 256
    homography:
      pairs: 256
      scored: 251
      generated_failed: 2
      real_unscorable: 3
      error_mean: 0.17668613186508617
      error_std: 0.1380018309215836
      similarity_mean: 0.8233138681349138
      inliers_real_median: 45.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    homography_error: 0.17668613186508617
    psnr: 20.07239635284734
    ssim: 0.7789050687809058
    state_rmse: 0.16882877051830292
    action_zeroed_homography:
      pairs: 256
      scored: 250
      generated_failed: 3
      real_unscorable: 3
      error_mean: 0.8062037258422244
      error_std: 0.2514357185793779
      similarity_mean: 0.19379627415777556
      inliers_real_median: 45.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    action_zeroed_homography_error: 0.8062037258422244
    action_zeroed_psnr: 12.290294858144193
    action_zeroed_ssim: 0.30250795594775504
    action_zeroed_state_rmse: 0.3171840012073517
    drift:
    - horizon: 1
      psnr: 20.281269354396027
      state_rmse: 0.14957338571548462
    - horizon: 2
      psnr: 16.04388682166892
      state_rmse: 0.1696619838476181
    - horizon: 3
      psnr: 13.904114685665057
      state_rmse: 0.17327608168125153
    - horizon: 4
      psnr: 12.414084681411099
      state_rmse: 0.19340534508228302
    - horizon: 5
      psnr: 11.482958788707883
      state_rmse: 0.18510664999485016
