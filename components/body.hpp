// Body: identity and simulation method of one deformable body entity.
#pragma once
#include <string>
#include <string_view>

namespace quilt {

enum class BodyMethod { Full, Subspace, Multidomain, Springs, TwoStep };

inline std::string_view to_string(BodyMethod m) {
  switch (m) {
    case BodyMethod::Full: return "full";
    case BodyMethod::Subspace: return "subspace";
    case BodyMethod::Multidomain: return "multidomain";
    case BodyMethod::Springs: return "springs";
    case BodyMethod::TwoStep: return "twostep";
  }
  return "?";
}

struct Body {
  std::string name;
  BodyMethod method = BodyMethod::Full;
};

}  // namespace quilt
