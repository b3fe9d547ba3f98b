# Reference values for test_satterthwaite.py::test_a_participant_sd_thousands_of_residual_sds_matches_lmertest
# Run from this folder:  Rscript lmm_huge_theta_reference.R
# (R 4.2.2, lme4 1.1-31, lmerTest 3.1-3). lmm_huge_theta.csv: 8 participants, residual SD 2e-4,
# participant SD 1 (a review's data set: theta = participant SD / residual SD is about 5120).
suppressPackageStartupMessages(library(lmerTest))
options(digits = 12)
d <- read.csv("lmm_huge_theta.csv")
d$condition <- factor(d$condition, levels = c("none", "static", "dynamic"))
m <- lmer(y ~ condition + trial + (1 | participant), d)
print(getME(m, "theta"))
print(as.data.frame(VarCorr(m))[, c("grp", "vcov")])
print(summary(m)$coefficients)
