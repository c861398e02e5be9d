// library_abi_layout(): quilt/abi.hpp's layout, evaluated with the library's own flags.
#include "quilt/abi.hpp"

namespace quilt {

AbiLayout library_abi_layout() { return caller_abi_layout(); }

}  // namespace quilt
