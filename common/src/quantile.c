#include "pendulum/quantile.h"

#include <math.h>
#include <string.h>

void qnt_hist_init(struct qnt_hist *h, int64_t *bins, int nbins, double width)
{
    memset(bins, 0, sizeof *bins * (size_t)nbins);
    h->bins = bins;
    h->nbins = nbins;
    h->width = width;
    h->n = 0;
    h->min = INFINITY;
    h->max = -INFINITY;
    h->sum = 0.0;
}

void qnt_hist_add(struct qnt_hist *h, double v)
{
    h->min = fmin(h->min, v);
    h->max = fmax(h->max, v);
    h->sum += v;
    h->n++;
    const double b = v > 0.0 ? floor(v / h->width) : 0.0;
    h->bins[b < h->nbins - 1 ? (int)b : h->nbins - 1]++;
}

double qnt_hist_mean(const struct qnt_hist *h)
{
    return h->n > 0 ? h->sum / (double)h->n : 0.0;
}

double qnt_hist_quantile(const struct qnt_hist *h, double q)
{
    if (h->n == 0) {
        return 0.0;
    }
    const int64_t want = (int64_t)ceil(q * (double)h->n);
    int64_t seen = 0;
    for (int i = 0; i < h->nbins; i++) {
        seen += h->bins[i];
        if (seen >= want) {
            return fmin((i + 1) * h->width, h->max);
        }
    }
    return h->max;
}

double qnt_sorted(const double *v, int n, double q)
{
    if (n <= 0) {
        return 0.0;
    }
    int k = (int)ceil(q * n) - 1;
    return v[k < 0 ? 0 : (k >= n ? n - 1 : k)];
}
