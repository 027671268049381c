# The four controllers' contour error on the zigzag against measurement noise and
# against an unmodelled payload (docs/robustness.md).
#
#   pdsc sweep sweeps/robustness.yaml --out results/sweeps/robustness
#
# writes results.csv (one row per run and error quantity/joint), summary.md (the
# tables in docs/robustness.md) and figures/. `pdsc sweep --params` lists every
# parameter that can be varied.
name: robustness
description: contour error of the four controllers against measurement noise and payload error
base:
  contour: zigzag          # the whole contour, 4 s
  # 10x looser than the study's default: the contour statistics agree to 4-5
  # significant digits with rtol 1e-6 / atol 1e-8 and noisy runs take half the time.
  rtol: 1.0e-5
  atol: 1.0e-7
  seed: 0
sweeps:
  - name: noise
    # Band-limited (50 Hz) noise of this RMS on every measured joint angle; the
    # controllers get the true velocity plus the noise's derivative ("direct").
    grid:
      controller: [TDC-PD, PSC, PDC-PD, PDSC]
      noise_sigma: [0.0, 1.0e-5, 1.0e-4, 3.0e-4, 1.0e-3]
  - name: payload
    # A point mass at the end effector the controllers do not know about
    # (the last link itself weighs 0.5 kg).
    grid:
      controller: [TDC-PD, PSC, PDC-PD, PDSC]
      payload_mass: [0.0, 0.25, 0.5, 1.0, 2.0]
  - name: seeds
    # How much of a difference between controllers one noise realisation makes:
    # the same noise level drawn from three seeds (seed 0 is shared with `noise`).
    base:
      noise_sigma: 3.0e-4
    grid:
      controller: [TDC-PD, PSC, PDC-PD, PDSC]
      seed: [0, 1, 2]
