# Cut-and-paste realism (Dwibedi et al., "Cut, Paste and Learn", ICCV 2017): every instance
# pasted with one of five blendings (equal weights here), one in five run across the image
# border (at most 25 % of it outside, as the peer), and 2-6 unannotated distractors on the surface.
# Masks stay the exact pasted shapes. Use: --config configs/synth/plants_realism.yaml
blend:
  none: 1.0
  gaussian: 1.0
  box: 1.0
  motion: 1.0
  poisson: 1.0
truncation:
  rate: 0.2
  max_fraction: 0.25
distractors:
  count: [2, 6]
