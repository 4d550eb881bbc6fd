# Paper profile: the appendix hyper-parameters (GPU-sized training in later stages). Data collection is the
# paper's already in the default profile.
collect:
  campaign: paper36
