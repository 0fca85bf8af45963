# @package _global_
# Fig. 14: developmental runs with 20, 40 and 100 growth iterations.
defaults:
  - override /scheme: developmental
experiment:
  name: dev_iterations
