// Lawson–Hanson NNLS in its original form: the whole matrix is carried in the orthogonal basis
// of the passive columns' QR factorization (Householder reflections when a column enters, Givens
// rotations when one leaves), so each active-set change costs O(m·n) rather than a fresh
// O(m·k²) factorization, and the dual on the active columns is read off the transformed
// right-hand side's tail.
#include "quilt/engine/linalg/nnls.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "quilt/engine/error.hpp"

namespace quilt {

namespace {

// Lawson & Hanson's test that an entering column is numerically independent of the passive
// ones: its new diagonal must not vanish next to the part already in their span.
constexpr double kIndependenceFactor = 0.01;

class ActiveSet {
 public:
  ActiveSet(const MatX& A, const VecX& b)
      : m_(int(A.rows())), n_(int(A.cols())), C_(A), d_(b), in_passive_(n_, 0), v_(m_) {}

  int rows() const { return m_; }
  int cols() const { return n_; }
  int size() const { return int(passive_.size()); }
  int column(int position) const { return passive_[position]; }
  bool passive(int j) const { return in_passive_[j] != 0; }

  /// Dual g_j = a_jᵀ(b − A x) for an active column, valid while x is the least-squares
  /// solution on the passive set (the residual then lives in the rows below k only).
  double dual(int j) const {
    const int k = size();
    return C_.col(j).tail(m_ - k).dot(d_.tail(m_ - k));
  }

  /// Tries to move active column t into the passive set. Refuses (returns false, nothing
  /// changed) when the column is numerically dependent on the passive ones or when its entry in
  /// the enlarged least-squares solution would not be positive: both can only come from
  /// round-off when the dual is positive, and entering such a column would cycle.
  bool enter(int t) {
    const int k = size();
    if (k >= m_) return false;
    const auto u = C_.col(t).tail(m_ - k);
    const double sigma = u.norm();
    if (!(sigma > 0)) return false;
    const double u0 = u(0);
    const double alpha = u0 > 0 ? -sigma : sigma;  // new diagonal, sign chosen against cancellation
    auto v = v_.head(m_ - k);
    v = u;
    v(0) -= alpha;
    const double beta = 1.0 / (sigma * (sigma + std::abs(u0)));  // 2 / vᵀv
    const double unorm = C_.col(t).head(k).norm();
    if (!((unorm + kIndependenceFactor * std::abs(alpha)) - unorm > 0)) return false;
    const double dk = d_(k) - beta * v(0) * v.dot(d_.tail(m_ - k));
    if (!(dk / alpha > 0)) return false;

    reflect(d_.tail(m_ - k), beta);
    for (int j = 0; j < n_; ++j)
      if (!in_passive_[j] && j != t) reflect(C_.col(j).tail(m_ - k), beta);
    C_.col(t).tail(m_ - k).setZero();
    C_(k, t) = alpha;
    passive_.push_back(t);
    in_passive_[t] = 1;
    return true;
  }

  /// Moves the passive column at `position` back to the active set, restoring the triangular
  /// form of the remaining passive columns with Givens rotations on neighbouring rows.
  void leave(int position) {
    const int k = size();
    for (int j = position + 1; j < k; ++j) {
      const int p = passive_[j];
      const double a = C_(j - 1, p), c2 = C_(j, p);
      const double r = std::hypot(a, c2);
      if (r == 0) continue;
      const double c = a / r, s = c2 / r;
      for (int q = 0; q < n_; ++q) rotate(C_(j - 1, q), C_(j, q), c, s);
      rotate(d_(j - 1), d_(j), c, s);
      C_(j, p) = 0;
    }
    in_passive_[passive_[position]] = 0;
    passive_.erase(passive_.begin() + position);
  }

  /// Least-squares solution on the passive set (by passive position), back substitution on R.
  void solve(VecX& z) const {
    const int k = size();
    z.resize(k);
    for (int i = k - 1; i >= 0; --i) {
      double s = d_(i);
      for (int j = i + 1; j < k; ++j) s -= C_(i, passive_[j]) * z(j);
      z(i) = s / C_(i, passive_[i]);
    }
  }

 private:
  template <class Segment>
  void reflect(Segment&& y, double beta) {
    const auto v = v_.head(y.size());
    const double s = beta * v.dot(y);
    y -= s * v;
  }
  static void rotate(double& x, double& y, double c, double s) {
    const double t = c * x + s * y;
    y = -s * x + c * y;
    x = t;
  }

  int m_, n_;
  MatX C_;                        // Qᵀ A: passive column at position i is zero below row i
  VecX d_;                        // Qᵀ b
  std::vector<int> passive_;      // passive columns in triangular order
  std::vector<char> in_passive_;
  VecX v_;                        // Householder vector of the last entering column
};

}  // namespace

NnlsResult solve_nnls(const MatX& A, const VecX& b, int max_iterations, double tolerance) {
  QUILT_ASSERT(A.rows() == b.size(), "solve_nnls: A.rows() must equal b.size()");
  QUILT_ASSERT(A.allFinite() && b.allFinite(), "solve_nnls: non-finite input");
  const int m = int(A.rows()), n = int(A.cols());
  if (max_iterations < 0) max_iterations = 3 * n;
  if (tolerance < 0) {
    const double col = n > 0 && m > 0 ? A.colwise().norm().maxCoeff() : 0.0;
    tolerance = 10 * std::numeric_limits<double>::epsilon() * std::max(m, n) * col * b.norm();
  }

  NnlsResult res;
  res.tolerance = tolerance;
  res.x = VecX::Zero(n);
  ActiveSet set(A, b);
  VecX w(n), z;
  constexpr double kNone = -std::numeric_limits<double>::infinity();

  for (;;) {
    for (int j = 0; j < n; ++j) w(j) = set.passive(j) ? kNone : set.dual(j);
    // Pick the entering column: the largest dual above tolerance that enter() accepts.
    int t = -1;
    bool capped = false;
    for (;;) {
      int best = -1;
      for (int j = 0; j < n; ++j)
        if (w(j) > tolerance && (best < 0 || w(j) > w(best))) best = j;
      if (best < 0) break;
      if (res.iterations >= max_iterations) {  // KKT not yet met: not converged
        capped = true;
        break;
      }
      if (set.enter(best)) {
        t = best;
        break;
      }
      w(best) = kNone;
    }
    if (capped) break;
    if (t < 0) {
      res.converged = true;
      break;
    }
    ++res.iterations;

    // Inner loop: move from x toward the unconstrained solution z on the passive set, stopping
    // where a passive entry reaches zero and dropping it, until z is strictly positive.
    for (;;) {
      set.solve(z);
      double step = std::numeric_limits<double>::infinity();
      int blocking = -1;
      for (int i = 0; i < set.size(); ++i) {
        if (z(i) > 0) continue;
        const double xi = res.x(set.column(i));
        const double denom = xi - z(i);
        const double s = denom > 0 ? xi / denom : 0.0;
        if (s < step) {
          step = s;
          blocking = i;
        }
      }
      if (blocking < 0) break;
      for (int i = 0; i < set.size(); ++i) {
        double& xi = res.x(set.column(i));
        xi += step * (z(i) - xi);
      }
      res.x(set.column(blocking)) = 0;
      for (int i = set.size() - 1; i >= 0; --i) {
        const int j = set.column(i);
        if (i == blocking || res.x(j) <= 0) {
          res.x(j) = 0;
          set.leave(i);
        }
      }
    }
    for (int i = 0; i < set.size(); ++i) res.x(set.column(i)) = z(i);
  }

  res.residual = n > 0 ? (A * res.x - b).norm() : b.norm();
  return res;
}

}  // namespace quilt
