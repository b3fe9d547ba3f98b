# Reference values for tests/analysis/test_mixed.py, from R lme4.
# Run from this folder:  Rscript lmm_reference.R
# Reads the CSVs written by generate_lmm_data.py (checked in) and prints, for
# each data set: REML fixed effects and standard errors of the interaction,
# additive and condition-only models, the ML log-likelihoods, the
# likelihood-ratio tests of anova() (which refits by ML), the variance
# components and isSingular().
suppressPackageStartupMessages(library(lme4))
options(digits = 12, width = 200)

levels_all <- c("none", "static", "dynamic", "dynamic_nolpv")

load_set <- function(path) {
  d <- read.csv(path)
  d$condition <- factor(d$condition, levels = intersect(levels_all, unique(d$condition)))
  d$participant <- factor(d$participant)
  d
}

show_fit <- function(label, m) {
  cat(sprintf("--- %s (%s)\n", label, if (isREML(m)) "REML" else "ML"))
  co <- summary(m)$coefficients
  for (i in seq_len(nrow(co))) {
    cat(sprintf("  %-28s estimate=%.10g  se=%.10g\n", rownames(co)[i], co[i, 1], co[i, 2]))
  }
  vc <- as.data.frame(VarCorr(m))
  cat(sprintf("  var_participant=%.10g  var_residual=%.10g  isSingular=%s\n",
              vc$vcov[1], vc$vcov[2], isSingular(m)))
  cat(sprintf("  logLik=%.10g\n", as.numeric(logLik(m))))
}

for (name in c("lmm_additive.csv", "lmm_interaction.csv", "lmm_singular.csv")) {
  cat(sprintf("=== %s\n", name))
  d <- load_set(name)
  m_full <- lmer(y ~ condition * trial + (1 | participant), data = d, REML = TRUE)
  m_add <- lmer(y ~ condition + trial + (1 | participant), data = d, REML = TRUE)
  m_cond <- lmer(y ~ condition + (1 | participant), data = d, REML = TRUE)
  show_fit("y ~ condition * trial + (1 | participant)", m_full)
  show_fit("y ~ condition + trial + (1 | participant)", m_add)
  show_fit("y ~ condition + (1 | participant)", m_cond)
  show_fit("ML y ~ condition * trial + (1 | participant)", update(m_full, REML = FALSE))
  show_fit("ML y ~ condition + trial + (1 | participant)", update(m_add, REML = FALSE))
  show_fit("ML y ~ condition + (1 | participant)", update(m_cond, REML = FALSE))
  a1 <- anova(m_add, m_full)   # refit = TRUE: both refitted by ML
  a2 <- anova(m_cond, m_add)
  cat(sprintf("  anova(m_add, m_full): Chisq=%.10g Df=%d p=%.10g\n",
              a1$Chisq[2], a1$Df[2], a1[["Pr(>Chisq)"]][2]))
  cat(sprintf("  anova(m_cond, m_add): Chisq=%.10g Df=%d p=%.10g\n",
              a2$Chisq[2], a2$Df[2], a2[["Pr(>Chisq)"]][2]))
}

# Contrasts of the selected model at the mean trial number, as analysis.mixed
# computes them: refit with trial centred at its mean, so each condition
# coefficient is a difference of predicted means there and the intercept is
# the predicted mean of the reference level; relevel() gives the contrast
# against "static". Wald z = estimate / se, p = 2 * pnorm(-|z|).
show_contrasts <- function(label, m) {
  co <- summary(m)$coefficients
  for (i in seq_len(nrow(co))) {
    z <- co[i, 1] / co[i, 2]
    cat(sprintf("  %s %-34s estimate=%.10g  se=%.10g  z=%.10g  p=%.10g\n",
                label, rownames(co)[i], co[i, 1], co[i, 2], z, 2 * pnorm(-abs(z))))
  }
}
final_terms <- c(lmm_additive.csv = "condition + trial_c",
                 lmm_interaction.csv = "condition * trial_c",
                 lmm_singular.csv = "condition + trial_c")
for (name in names(final_terms)) {
  d <- load_set(name)
  d$trial_c <- d$trial - mean(d$trial)
  cat(sprintf("=== contrasts %s: y ~ %s + (1 | participant), trial_c = trial - %.10g\n",
              name, final_terms[[name]], mean(d$trial)))
  f_none <- as.formula(sprintf("y ~ %s + (1 | participant)", final_terms[[name]]))
  show_contrasts("ref=none  ", lmer(f_none, data = d, REML = TRUE))
  d$condition <- relevel(d$condition, ref = "static")
  show_contrasts("ref=static", lmer(f_none, data = d, REML = TRUE))
}
