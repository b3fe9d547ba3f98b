# Reference values of Cohen's d_z and its exact 95 % CI for tests/analysis/test_stats.py.
# Run from this folder:  Rscript dz_reference.R   (R 4.2.2, base R only)
#
# d_z = mean(d) / sd(d); t = d_z * sqrt(n) ~ noncentral t(n - 1, ncp = delta * sqrt(n)).
# The CI inverts R's own noncentral t CDF, pt(q, df, ncp) (Lenth 1989, AS 243),
# an implementation independent of scipy's:
#   lower: uniroot(function(ncp) pt(t, n - 1, ncp) - 0.975, ...)$root / sqrt(n)
#   upper: uniroot(function(ncp) pt(t, n - 1, ncp) - 0.025, ...)$root / sqrt(n)
# (Steiger & Fouladi 1997; the method of MBESS::ci.sm for a standardised mean).
options(digits = 12)

dz_ci <- function(d) {
  n <- length(d)
  dz <- mean(d) / sd(d)
  t <- dz * sqrt(n)
  # pt() warns "full precision may not have been achieved" at bracket ends far from the root
  f <- function(q) uniroot(function(ncp) suppressWarnings(pt(t, n - 1, ncp)) - q,
                           c(t - 20 - abs(t), t + 20 + abs(t)), tol = 1e-13)$root / sqrt(n)
  c(n = n, dz = dz, low = f(0.975), high = f(0.025))
}

show <- function(label, d) {
  r <- dz_ci(d)
  cat(sprintf("%-12s n=%d dz=%.12g low=%.12g high=%.12g\n", label, r[["n"]], r[["dz"]],
              r[["low"]], r[["high"]]))
}

# the differences x - y of the vectors used in test_stats.py
show("small",  c(1.0, 2.0, 3.0, 4.0, 5.0) - c(1.2, 2.1, 3.5, 4.2, 5.9))
show("medium", c(0.31, -0.12, 0.55, 0.08, 0.47, 0.22, -0.05, 0.39, 0.61, 0.15))
show("large",  c(2.1, 1.8, 2.6, 2.2, 1.9, 2.4))
show("negative", c(-0.8, -1.1, 0.2, -0.5, -1.4, -0.3, -0.9, 0.1, -0.7, -1.2, -0.6, -0.4))
