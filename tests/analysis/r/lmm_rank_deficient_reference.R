# Reference values for test_mixed.py::test_an_aliased_interaction_column_is_dropped_as_lme4_does
# Run from this folder:  Rscript lmm_rank_deficient_reference.R
# (R 4.2.2, lme4 1.1-31, lmerTest 3.1-3). lmm_nolpv_one_trial.csv: dynamic_nolpv has trial 1 only
# (a review's data set), so conditiondynamic_nolpv:trial is aliased and lme4 drops that column alone.
suppressPackageStartupMessages(library(lmerTest))
options(digits = 12)
d <- read.csv("lmm_nolpv_one_trial.csv")
d$condition <- factor(d$condition, levels = c("none", "static", "dynamic", "dynamic_nolpv"))
full <- lmer(y ~ condition * trial + (1 | participant), data = d, REML = FALSE)
red <- lmer(y ~ condition + trial + (1 | participant), data = d, REML = FALSE)
print(anova(red, full))
m <- lmer(y ~ condition * trial + (1 | participant), data = d, REML = TRUE)
tref <- mean(d$trial)
cn <- names(fixef(m))
row <- function(l) {
  r <- numeric(length(cn)); r[cn == "(Intercept)"] <- 1; r[cn == "trial"] <- tref
  r[cn == paste0("condition", l)] <- 1; r[cn == paste0("condition", l, ":trial")] <- tref; r
}
for (ab in list(c("static", "none"), c("dynamic", "none"), c("dynamic_nolpv", "none")))
  print(cbind(contrast = paste(ab, collapse = " - "), contest1D(m, row(ab[1]) - row(ab[2]))))
