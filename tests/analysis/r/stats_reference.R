# Reference values for tests/analysis/test_stats.py, from base R (stats).
# Run from this folder:  Rscript stats_reference.R
# The same numbers are written in the test; differences are x - y in both.
options(digits = 12)

# A: normally distributed differences (a paired t-test case), 12 participants
x_a <- c(0.21, 0.18, 0.25, 0.19, 0.23, 0.20, 0.22, 0.17, 0.24, 0.26, 0.19, 0.21)
y_a <- c(0.14, 0.13, 0.16, 0.15, 0.12, 0.14, 0.17, 0.11, 0.13, 0.18, 0.15, 0.12)
# B: one outlying difference (Shapiro-Wilk rejects; Wilcoxon case), no ties, no zeros
x_b <- c(0.322, 0.311, 0.342, 0.324, 0.287, 0.335, 0.331, 0.345, 0.347, 0.269, 0.7, 0.319)
y_b <- c(0.31, 0.28, 0.35, 0.30, 0.27, 0.33, 0.29, 0.36, 0.32, 0.26, 0.34, 0.30)

s <- shapiro.test(x_a - y_a)
cat(sprintf("shapiro.test(x_a - y_a): W=%.12g p=%.12g\n", s$statistic, s$p.value))
s <- shapiro.test(x_a)
cat(sprintf("shapiro.test(x_a): W=%.12g p=%.12g\n", s$statistic, s$p.value))
tt <- t.test(x_a, y_a, paired = TRUE)
cat(sprintf("t.test(x_a, y_a, paired=TRUE): t=%.12g df=%g p=%.12g\n", tt$statistic, tt$parameter, tt$p.value))
s <- shapiro.test(x_b - y_b)
cat(sprintf("shapiro.test(x_b - y_b): W=%.12g p=%.12g\n", s$statistic, s$p.value))
w <- wilcox.test(x_b, y_b, paired = TRUE, exact = TRUE)
n <- length(x_b)
cat(sprintf("wilcox.test(x_b, y_b, paired=TRUE, exact=TRUE): V=%g min(V, n(n+1)/2-V)=%g p=%.12g\n",
            w$statistic, min(w$statistic, n * (n + 1) / 2 - w$statistic), w$p.value))
p <- c(0.01, 0.04, 0.03, 0.005, 0.2, NA, 0.04)
cat("p.adjust(c(0.01, 0.04, 0.03, 0.005, 0.2, NA, 0.04), 'BH'):",
    sprintf("%.12g", p.adjust(p, method = "BH")), "\n")

# C: ties among the |differences| (the first two), no zeros, 10 participants: R leaves the exact
# distribution for the normal approximation with continuity correction (its default, correct = TRUE)
x_c <- 0.2 + c(0.01, 0.01, 0.03, 0.04, 0.05, 0.06, 0.07, -0.08, 0.09, 0.50)
y_c <- rep(0.2, 10)
w <- suppressWarnings(wilcox.test(x_c, y_c, paired = TRUE))
cat(sprintf("wilcox.test(x_c, y_c, paired=TRUE): V=%g p=%.12g\n", w$statistic, w$p.value))
# D: data set B with two zero differences added: R drops them and, with zeros, uses the
# normal approximation with continuity correction too
x_d <- c(x_b, 0.5, 0.6)
y_d <- c(y_b, 0.5, 0.6)
w <- suppressWarnings(wilcox.test(x_d, y_d, paired = TRUE))
cat(sprintf("wilcox.test(x_d, y_d, paired=TRUE): V=%g p=%.12g\n", w$statistic, w$p.value))
# E: all five differences equal (0.5): every |difference| ties
x_e <- c(1, 2, 3, 4, 5)
w <- suppressWarnings(wilcox.test(x_e, x_e - 0.5, paired = TRUE))
cat(sprintf("wilcox.test(x_e, x_e - 0.5, paired=TRUE): V=%g p=%.12g\n", w$statistic, w$p.value))
# F: data set A at alpha = 0.3 (its |differences| tie)
w <- suppressWarnings(wilcox.test(x_a, y_a, paired = TRUE))
cat(sprintf("wilcox.test(x_a, y_a, paired=TRUE): V=%g p=%.12g\n", w$statistic, w$p.value))
