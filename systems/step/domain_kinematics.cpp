#include "systems/step/domain_kinematics.hpp"

#include <cmath>

#include <Eigen/SVD>

namespace quilt {

Mat3 rotation_exp(const Vec3& theta) {
  const double a = theta.norm();
  const Mat3 K = skew(theta);
  if (a < 1e-8) return Mat3::Identity() + K + 0.5 * K * K;
  return Mat3::Identity() + (std::sin(a) / a) * K + ((1.0 - std::cos(a)) / (a * a)) * K * K;
}

Mat3 nearest_rotation(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 U = svd.matrixU();
  if ((U * svd.matrixV().transpose()).determinant() < 0) U.col(2) *= -1.0;
  return U * svd.matrixV().transpose();
}

std::vector<DomainRef> gather_domains(DomainReads registry, const SubspaceModel& model,
                                      const PartitionData& partition) {
  std::vector<DomainRef> out;
  gather_domains(registry, model, partition, out);
  return out;
}

void gather_domains(DomainReads registry, const SubspaceModel& model, const PartitionData& partition,
                    std::vector<DomainRef>& out) {
  out.resize(model.domains.size());
  for (std::size_t i = 0; i < model.domains.size(); ++i) {
    const Entity e = model.domains[i];
    DomainRef& d = out[i];
    d.info = &partition.domains[i];
    d.basis = registry.get<const Basis>(e).data.get();
    d.rows = i < model.basis_rows.size() ? &model.basis_rows[i] : nullptr;
    d.sandwich = registry.get<const SandwichTerms>(e).data.get();
    // The pools hold non-const objects; DomainRef hands the mutable pointers out only against
    // a WriteKey, which only a writer's Access makes.
    d.bind(const_cast<RigidFrame*>(&registry.get<const RigidFrame>(e)),
           const_cast<ReducedState*>(&registry.get<const ReducedState>(e)),
           const_cast<DomainForces*>(&registry.get<const DomainForces>(e)));
    d.r = model.modes[i];
    d.nq = model.size[i];
    d.offset = model.offset[i];
  }
}

void compute_local_positions(const VecX& rest_x, const DomainInfo& info, const BasisData& basis,
                             const VecX& q, VecX& out) {
  const int n = static_cast<int>(info.vertices.size());
  out.resize(3 * n);
  out.noalias() = basis.U * q;
  for (int k = 0; k < n; ++k) out.segment<3>(3 * k) += rest_local(rest_x, info, info.vertices[k]);
}

void velocity_map(const DomainRef& d, int k, const Vec3& local_position,
                  Eigen::Ref<Eigen::Matrix<double, 3, Eigen::Dynamic>> G) {
  const Mat3& R = d.frame->R;
  G.leftCols(d.r).noalias() = R * d.basis->U.middleRows<3>(3 * k);
  if (d.nq > d.r) {
    G.middleCols<3>(d.r).setIdentity();
    G.middleCols<3>(d.r + 3) = -skew(R * local_position);
  }
}

void add_geometric_stiffness(const DomainRef& d, int k, const Vec3& local_position, const Vec3& f,
                             Eigen::Ref<MatX> K) {
  add_geometric_stiffness(d, k, local_position, f, f, K);
}

void add_geometric_stiffness(const DomainRef& d, int k, const Vec3& local_position, const Vec3& f_q,
                             const Vec3& f_rigid, Eigen::Ref<MatX> K) {
  if (d.nq == d.r) return;
  const int r = d.r;
  const Mat3& R = d.frame->R;
  const auto Uk = d.basis->U.middleRows<3>(3 * k);
  // −U_kᵀRᵀ[f]× = ([f]× R U_k)ᵀ, since [f]× is skew.
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> FRU;  // per-thread scratch, grown once
  FRU.resize(3, r);
  FRU.noalias() = (skew(f_q) * R) * Uk;
  K.block(0, r + 3, r, 3) += FRU.transpose();
  const Mat3 F = skew(f_rigid);
  K.block<3, 3>(r + 3, r + 3) -= F * skew(R * local_position);
  if (f_rigid != f_q) FRU.noalias() = (F * R) * Uk;
  K.block(r + 3, 0, 3, r) += FRU;
}

void deformed_inertia(const DomainInfo& info, const SandwichData& s, const VecX& q, Mat3& J,
                      Eigen::Matrix<double, 3, Eigen::Dynamic>& B) {
  // J_ab(q) = −Σ m x̃ᵀ E_a E_b x̃ = J̄_ab − qᵀ(t_ab + t_ba) − qᵀ T_ab q, and row a of
  // B = −Σ m [U q]× U is −(S_a q)ᵀ. The products go through one per-thread scratch vector
  // (grown on the first step), so a warm step allocates nothing here.
  const int r = static_cast<int>(q.size());
  thread_local VecX tmp;
  tmp.resize(r);
  B.resize(3, r);
  for (int a = 0; a < 3; ++a) {
    tmp.noalias() = s.S[a] * q;
    B.row(a) = -tmp.transpose();
    for (int b = 0; b < 3; ++b) {
      tmp.noalias() = s.T[a][b] * q;
      J(a, b) = info.rest_inertia(a, b) - q.dot(s.t[a][b]) - q.dot(s.t[b][a]) - q.dot(tmp);
    }
  }
}

void domain_mass_matrix(const DomainRef& d, InertiaModel model, Eigen::Ref<MatX> M) {
  const int r = d.r;
  QUILT_ASSERT(M.rows() == d.nq && M.cols() == d.nq, "domain_mass_matrix: M must be nq × nq");
  M.setZero();
  M.topLeftCorner(r, r).setIdentity();
  if (d.nq == r) return;
  const Mat3& R = d.frame->R;
  M.block<3, 3>(r, r) = d.info->mass * Mat3::Identity();
  if (model == InertiaModel::Paper) {
    M.block<3, 3>(r + 3, r + 3) = R * d.info->rest_inertia * R.transpose();
    return;
  }
  Mat3 J;
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> B;
  deformed_inertia(*d.info, *d.sandwich, d.reduced->q, J, B);
  M.block<3, 3>(r + 3, r + 3) = R * J * R.transpose();
  M.block(r + 3, 0, 3, r).noalias() = (-R) * B;
  M.block(0, r + 3, r, 3) = M.block(r + 3, 0, 3, r).transpose();
}

}  // namespace quilt
