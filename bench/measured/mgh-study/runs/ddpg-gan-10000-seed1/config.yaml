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
dataset: /work/rq3/work/data-10000
output: /work/rq3/mgh-study/runs/ddpg-gan-10000-seed1
variant: ddpg-gan
world_model: /work/rq3/work/gan-10000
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
  dataset_hash: 4787eb4af85cbae1
  git_revision: 75ed5e2
  dataset_transitions: 9988
  world_model_fidelity:
    model: gan
    pairs: 256
    homography:
      pairs: 256
      scored: 254
      generated_failed: 0
      real_unscorable: 2
      error_mean: 0.1617834212424028
      error_std: 0.10512341188367584
      similarity_mean: 0.8382165787575973
      inliers_real_median: 41.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    homography_error: 0.1617834212424028
    psnr: 20.121808732972774
    ssim: 0.778624467946216
    state_rmse: 0.1371835470199585
    action_zeroed_homography:
      pairs: 256
      scored: 254
      generated_failed: 0
      real_unscorable: 2
      error_mean: 0.7024363569055795
      error_std: 0.27258197129532197
      similarity_mean: 0.2975636430944205
      inliers_real_median: 41.0
      config:
        tau: 3.0
        min_inliers: 10
        upscale: 1
        ratio: 0.75
        ransac_threshold: 3.0
    action_zeroed_homography_error: 0.7024363569055795
    action_zeroed_psnr: 12.91378682531088
    action_zeroed_ssim: 0.3545068688771602
    action_zeroed_state_rmse: 0.4002249538898468
    drift:
    - horizon: 1
      psnr: 20.440076806056652
      state_rmse: 0.14199547469615936
    - horizon: 2
      psnr: 16.83011575303225
      state_rmse: 0.1364373415708542
    - horizon: 3
      psnr: 14.677158034459298
      state_rmse: 0.15696203708648682
    - horizon: 4
      psnr: 13.256738292117063
      state_rmse: 0.16915765404701233
    - horizon: 5
      psnr: 12.179438356496693
      state_rmse: 0.1561872363090515
