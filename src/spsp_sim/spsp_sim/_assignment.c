/* Batched minimum-cost assignment (Hungarian algorithm with potentials, O(n^2 m) per problem).
 *
 * The food task's reward needs an optimal sheep-to-food matching in every environment at every
 * step; calling scipy once per environment costs more in call overhead than in solving. This
 * solves a whole batch in one call. Rows and columns can be masked out per problem; the smaller
 * side is matched completely. Outputs the mean and the max of the matched costs (0 when empty)
 * and, when `out_row` [batch x rows] is not NULL, each row's own matched cost (a present row
 * left unmatched, where rows outnumber columns, gets the mean; an absent row 0): the food
 * task's per-sheep reward.
 *
 * Warm start, for square problems: `row_potential` [batch x rows] holds row duals from the
 * previous call (any values are valid) and receives the new ones. Column duals are rebuilt by
 * reduction, v_j = min_i (c_ij - u_i), which makes every start dual-feasible, so the result is
 * exact whatever it holds; when costs moved little since the last call, most rows find their
 * column in one scan. Rectangular problems start from zero duals: there, a column left unmatched
 * must end with v_j = 0, which an arbitrary start would not guarantee.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

int spsp_batched_assignment(const double *cost, const uint8_t *row_ok, const uint8_t *col_ok,
                            int64_t batch, int64_t rows, int64_t cols, double *row_potential,
                            double *out_mean, double *out_max, double *out_row) {
  int64_t size = (rows > cols ? rows : cols) + 1;
  int64_t *ri = malloc(sizeof(int64_t) * size), *ci = malloc(sizeof(int64_t) * size);
  int64_t *p = malloc(sizeof(int64_t) * size), *way = malloc(sizeof(int64_t) * size);
  double *u = malloc(sizeof(double) * size), *v = malloc(sizeof(double) * size);
  double *minv = malloc(sizeof(double) * size);
  uint8_t *used = malloc(size);
  double *a = malloc(sizeof(double) * size * size);
  if (!ri || !ci || !p || !way || !u || !v || !minv || !used || !a) {
    free(ri); free(ci); free(p); free(way); free(u); free(v); free(minv); free(used); free(a);
    return -1;
  }
  for (int64_t b = 0; b < batch; ++b) {
    const double *c = cost + b * rows * cols;
    int64_t nr = 0, nc = 0;
    for (int64_t i = 0; i < rows; ++i) if (row_ok[b * rows + i]) ri[nr++] = i;
    for (int64_t j = 0; j < cols; ++j) if (col_ok[b * cols + j]) ci[nc++] = j;
    out_mean[b] = 0.0;
    out_max[b] = 0.0;
    double *own = out_row ? out_row + b * rows : NULL;
    for (int64_t i = 0; own && i < rows; ++i) own[i] = row_ok[b * rows + i] ? NAN : 0.0;
    if (nr == 0 || nc == 0) {
      for (int64_t i = 0; own && i < rows; ++i) own[i] = 0.0;
      continue;
    }
    /* a is n x m with n <= m (1-based), transposed when there are more rows than columns */
    int transpose = nr > nc;
    int64_t n = transpose ? nc : nr, m = transpose ? nr : nc;
    for (int64_t i = 1; i <= n; ++i)
      for (int64_t j = 1; j <= m; ++j)
        a[i * size + j] = transpose ? c[ri[j - 1] * cols + ci[i - 1]]
                                    : c[ri[i - 1] * cols + ci[j - 1]];
    double *warm = row_potential + b * rows;
    int square = n == m;
    for (int64_t j = 0; j <= m; ++j) { p[j] = 0; way[j] = 0; v[j] = 0.0; }
    u[0] = 0.0;
    for (int64_t i = 1; i <= n; ++i) u[i] = square ? warm[ri[i - 1]] : 0.0;
    for (int64_t j = 1; square && j <= m; ++j) {
      double low = INFINITY;
      for (int64_t i = 1; i <= n; ++i) {
        double r = a[i * size + j] - u[i];
        if (r < low) low = r;
      }
      v[j] = low;
    }
    for (int64_t i = 1; i <= n; ++i) {
      p[0] = i;
      int64_t j0 = 0;
      for (int64_t j = 0; j <= m; ++j) { minv[j] = INFINITY; used[j] = 0; }
      do {
        used[j0] = 1;
        int64_t i0 = p[j0], j1 = 0;
        double delta = INFINITY;
        for (int64_t j = 1; j <= m; ++j) {
          if (used[j]) continue;
          double cur = a[i0 * size + j] - u[i0] - v[j];
          if (cur < minv[j]) { minv[j] = cur; way[j] = j0; }
          if (minv[j] < delta) { delta = minv[j]; j1 = j; }
        }
        for (int64_t j = 0; j <= m; ++j) {
          if (used[j]) { u[p[j]] += delta; v[j] -= delta; }
          else minv[j] -= delta;
        }
        j0 = j1;
      } while (p[j0] != 0);
      do { int64_t j1 = way[j0]; p[j0] = p[j1]; j0 = j1; } while (j0);
    }
    double total = 0.0, worst = 0.0;
    for (int64_t j = 1; j <= m; ++j) {
      if (!p[j]) continue;
      double x = a[p[j] * size + j];
      total += x;
      if (x > worst) worst = x;
      if (own) own[transpose ? ri[j - 1] : ri[p[j] - 1]] = x;
    }
    if (square)
      for (int64_t i = 1; i <= n; ++i) warm[ri[i - 1]] = u[i];
    out_mean[b] = total / (double)n;
    out_max[b] = worst;
    for (int64_t i = 0; own && i < rows; ++i)
      if (isnan(own[i])) own[i] = out_mean[b];
  }
  free(ri); free(ci); free(p); free(way); free(u); free(v); free(minv); free(used); free(a);
  return 0;
}
