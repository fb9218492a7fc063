/*
 * The one percentile helper of the daemon and the simulator: a fixed-bin histogram of a
 * non-negative quantity (a timing, in us) over a whole run, and the nearest-rank quantile of a
 * sorted window. The bins are the caller's memory, so adding a value never allocates.
 */
#ifndef PENDULUM_QUANTILE_H
#define PENDULUM_QUANTILE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

struct qnt_hist {
    int64_t *bins;      /* caller's, nbins long; the last bin takes everything beyond */
    int nbins;
    double width;       /* bin width, in the unit of the values */
    int64_t n;
    double min, max, sum;
};

/** Empties @p h over @p bins (nbins of them, each @p width wide from 0). */
void qnt_hist_init(struct qnt_hist *h, int64_t *bins, int nbins, double width);

/** Adds one value; a negative one counts in the first bin (and as itself in min and mean). */
void qnt_hist_add(struct qnt_hist *h, double v);

/** Mean of the values added, 0 when none. */
double qnt_hist_mean(const struct qnt_hist *h);

/**
 * The upper edge of the bin holding the @p q quantile (0 < q <= 1), no more than the maximum:
 * never below the true quantile, at most one bin above it. 0 when empty.
 */
double qnt_hist_quantile(const struct qnt_hist *h, double q);

/** Nearest-rank @p q quantile of @p n values sorted ascending; 0 when n is 0. */
double qnt_sorted(const double *v, int n, double q);

#ifdef __cplusplus
}
#endif

#endif
