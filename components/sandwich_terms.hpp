// SandwichTerms: precomputed sums for the fictitious forces in the local frame (DESIGN §2,
// paper Eq. 3–4 via Kim & James 2011's fast sandwich transform), per domain, with E_a = [e_a]×:
//   s_a  = Σ m_k U_kᵀ E_a X̂_k   (r)        S_a  = Σ m_k U_kᵀ E_a U_k   (r × r)
//   t_ab = Σ m_k U_kᵀ E_a E_b X̂_k (r)      T_ab = Σ m_k U_kᵀ E_a E_b U_k (r × r)
#pragma once
#include <array>
#include <memory>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct SandwichData {
  std::array<VecX, 3> s;
  std::array<MatX, 3> S;
  std::array<std::array<VecX, 3>, 3> t;
  std::array<std::array<MatX, 3>, 3> T;
};

struct SandwichTerms {
  std::shared_ptr<const SandwichData> data;
};

}  // namespace quilt
