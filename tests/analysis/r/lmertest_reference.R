# Reference values for tests/analysis/test_satterthwaite.py, from R lmerTest.
# Run from this folder:  Rscript lmertest_reference.R > /dev/null
# (R 4.2.2, lme4 1.1-31, lmerTest 3.1-3; the versions are written into the output.)
#
# Reads the CSVs written by generate_lmm_data.py (checked in) and writes
# lmertest_reference.csv (checked in, parsed by the test): for each data set
# and each model kind, fitted with
#
#   lmerTest::lmer(y ~ <terms> + (1 | participant), data = d, REML = TRUE)
#
#   - one row per fixed effect from summary(m)$coefficients (Estimate,
#     Std. Error, df, t value, Pr(>|t|): Satterthwaite df, lmerTest's default
#     ddf = "Satterthwaite"), with the 95 % CI of
#     contest1D(m, L, ddf = "Satterthwaite", confint = TRUE, level = 0.95)
#     for the unit vector L of that coefficient;
#   - one row per condition contrast a - b (every pair of levels present, in
#     the order none, static, dynamic, dynamic_nolpv) from
#     contest1D(m, L, ddf = "Satterthwaite", confint = TRUE, level = 0.95)
#     with L = x(a, t) - x(b, t), x the fixed-effect design row of a level at
#     trial t and t = mean(d$trial), as analysis.mixed defines contrasts;
#   - the variance components and isSingular(m).
#
# At a singular fit (lmm_singular.csv) lme4 returns theta = 0 and lmerTest
# still computes Satterthwaite df from the numerical Hessian in
# (theta, sigma); the "boundary" column records isSingular(m).
suppressPackageStartupMessages(library(lmerTest))

levels_all <- c("none", "static", "dynamic", "dynamic_nolpv")
terms <- c(interaction = "condition * trial", additive = "condition + trial",
           condition = "condition")
data_sets <- c("lmm_additive.csv", "lmm_interaction.csv", "lmm_singular.csv",
               "lmm_unbalanced.csv")

load_set <- function(path) {
  d <- read.csv(path)
  d$condition <- factor(d$condition, levels = intersect(levels_all, unique(d$condition)))
  d$participant <- factor(d$participant)
  d
}

# Fixed-effect design row of condition `level` at trial `t`, by lme4's coefficient names.
design_row <- function(names, level, t) {
  row <- numeric(length(names))
  row[names == "(Intercept)"] <- 1
  row[names == "trial"] <- t
  row[names == paste0("condition", level)] <- 1
  row[names == paste0("condition", level, ":trial")] <- t
  row
}

fmt <- function(x) trimws(formatC(x, digits = 15, format = "g"))
rows <- list()
add_row <- function(...) rows[[length(rows) + 1]] <<- data.frame(..., stringsAsFactors = FALSE)

for (name in data_sets) {
  d <- load_set(name)
  t_ref <- mean(d$trial)
  for (kind in names(terms)) {
    f <- as.formula(sprintf("y ~ %s + (1 | participant)", terms[[kind]]))
    m <- lmer(f, data = d, REML = TRUE)
    vc <- as.data.frame(VarCorr(m))
    common <- list(data_set = name, model = kind, boundary = isSingular(m),
                   var_participant = fmt(vc$vcov[1]), var_residual = fmt(vc$vcov[2]),
                   trial_ref = fmt(t_ref))
    co <- summary(m)$coefficients   # ddf = "Satterthwaite"
    cn <- names(fixef(m))
    for (j in seq_len(nrow(co))) {
      L <- as.numeric(cn == rownames(co)[j])
      ci <- contest1D(m, L, ddf = "Satterthwaite", confint = TRUE, level = 0.95)
      do.call(add_row, c(list(what = "coefficient", term = rownames(co)[j],
        estimate = fmt(co[j, "Estimate"]), se = fmt(co[j, "Std. Error"]),
        df = fmt(co[j, "df"]), t = fmt(co[j, "t value"]), p = fmt(co[j, "Pr(>|t|)"]),
        ci_low = fmt(ci$lower), ci_high = fmt(ci$upper),
        r_call = sprintf("summary(lmer(%s, REML = TRUE))$coefficients; contest1D(m, L, confint = TRUE)",
                         deparse(f))), common))
    }
    lv <- levels(d$condition)
    for (i in seq_along(lv)) for (k in seq_along(lv)) if (k > i) {
      a <- lv[k]; b <- lv[i]
      L <- design_row(cn, a, t_ref) - design_row(cn, b, t_ref)
      ct <- contest1D(m, L, ddf = "Satterthwaite", confint = TRUE, level = 0.95)
      do.call(add_row, c(list(what = "contrast", term = sprintf("%s - %s", a, b),
        estimate = fmt(ct$Estimate), se = fmt(ct[["Std. Error"]]), df = fmt(ct$df),
        t = fmt(ct[["t value"]]), p = fmt(ct[["Pr(>|t|)"]]),
        ci_low = fmt(ct$lower), ci_high = fmt(ct$upper),
        r_call = sprintf("contest1D(lmer(%s, REML = TRUE), L = c(%s), ddf = \"Satterthwaite\", confint = TRUE)",
                         deparse(f), paste(fmt(L), collapse = ", "))), common))
    }
  }
}
out <- do.call(rbind, rows)
writeLines(sprintf("# R %s, lme4 %s, lmerTest %s; written by lmertest_reference.R",
                   paste(R.version$major, R.version$minor, sep = "."),
                   packageVersion("lme4"), packageVersion("lmerTest")),
           "lmertest_reference.csv")
suppressWarnings(write.table(out, "lmertest_reference.csv", sep = ",", row.names = FALSE,
                             append = TRUE, qmethod = "double"))
print(out[, c("data_set", "model", "what", "term", "df", "p", "boundary")])
