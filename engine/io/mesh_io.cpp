// Readers for Gmsh .msh (ASCII 2.2 / 4.1), TetGen .node/.ele and VegaFEM .veg tet meshes, and
// the Gmsh 4.1 ASCII writer. Files are read whole and tokenised in place with std::from_chars.
#include "quilt/engine/io/mesh_io.hpp"

#include "quilt/engine/io/atomic_file.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <new>
#include <optional>
#include <string_view>
#include <system_error>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Geometry>  // cross(), used by signed_tet_volume

#include "quilt/engine/fem/tet_kernel.hpp"
#include "quilt/engine/io/mesh_check.hpp"

namespace quilt {
namespace detail {
namespace {

namespace fs = std::filesystem;

// Parsers throw this internally so that every read can fail in one line; it never leaves this
// file (load_tet_mesh turns it into a Result).
struct ParseFailure {
  Error error;
};

std::string quote(std::string_view s) {
  constexpr size_t kMax = 40;
  std::string out = "'";
  out += s.substr(0, kMax);
  if (s.size() > kMax) out += "...";
  return out + "'";
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::optional<std::string> read_whole_file(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return std::nullopt;
  std::string text;
  char buf[1 << 16];
  size_t got;
  while ((got = std::fread(buf, 1, sizeof buf, f)) > 0) text.append(buf, got);
  const bool bad = std::ferror(f) != 0;
  std::fclose(f);
  if (bad) return std::nullopt;
  return text;
}

/// Whitespace tokeniser over a whole file that keeps 1-based line numbers. `comment` starts a
/// comment to end of line (0 for none); `marker` starts a section keyword ('$' msh, '*' veg).
class Reader {
 public:
  Reader(std::string path, std::string text, char comment, char marker)
      : path_(std::move(path)), text_(std::move(text)), comment_(comment), marker_(marker) {
    p_ = text_.data();
    end_ = p_ + text_.size();
  }

  const std::string& path() const { return path_; }
  int line() const { return line_; }
  int token_line() const { return tok_line_; }

  [[noreturn]] void fail(int line, std::string message) const {
    throw ParseFailure{Error{path_, line, "", std::move(message)}};
  }

  /// Skips blanks, newlines and comments; false at end of file.
  bool skip_space() {
    while (p_ < end_) {
      const char c = *p_;
      if (c == '\n') {
        ++line_;
        ++p_;
      } else if (is_blank(c)) {
        ++p_;
      } else if (comment_ && c == comment_) {
        while (p_ < end_ && *p_ != '\n') ++p_;
      } else {
        return true;
      }
    }
    return false;
  }

  /// Skips blanks on the current line; true if a token follows on it.
  bool skip_inline_space() {
    while (p_ < end_) {
      const char c = *p_;
      if (is_blank(c)) {
        ++p_;
      } else if (c == '\n' || (comment_ && c == comment_)) {
        return false;
      } else {
        return true;
      }
    }
    return false;
  }

  /// Next character after skip_space(), 0 at end of file.
  char peek() { return skip_space() ? *p_ : '\0'; }

  /// Next token, on this or a later line.
  std::string_view token(const char* what) {
    if (!skip_space()) fail(eof_line(), std::string("truncated file: expected ") + what);
    return take();
  }

  /// Next token, which must be on the current line (records are one line each).
  std::string_view token_in_line(const char* what) {
    if (!skip_inline_space())
      fail(line_, std::string("line ends early: expected ") + what);
    return take();
  }

  /// Moves past the end of the current line.
  void skip_line() {
    while (p_ < end_ && *p_ != '\n') ++p_;
    if (p_ < end_) {
      ++p_;
      ++line_;
    }
  }

  long long integer(std::string_view tok, const char* what) const {
    if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
    long long v = 0;
    const auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (ec == std::errc::result_out_of_range)
      fail(tok_line_, "integer out of range " + quote(tok) + " (" + what + ")");
    if (ec != std::errc() || ptr != tok.data() + tok.size() || tok.empty())
      fail(tok_line_, "malformed number " + quote(tok) + " (expected an integer: " + what + ")");
    return v;
  }

  double real(std::string_view tok, const char* what) const {
    if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
    double v = 0;
    const auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (ec == std::errc::result_out_of_range)
      fail(tok_line_, "number out of range " + quote(tok) + " (" + what + ")");
    if (ec != std::errc() || ptr != tok.data() + tok.size() || tok.empty())
      fail(tok_line_, "malformed number " + quote(tok) + " (expected " + what + ")");
    return v;
  }

  long long int_in_line(const char* what) { return integer(token_in_line(what), what); }
  long long int_any(const char* what) { return integer(token(what), what); }
  double real_any(const char* what) { return real(token(what), what); }

  /// Before record `done` of `total` declared at `header_line`: fails if the file or the
  /// section ends first.
  void expect_record(long long done, long long total, const char* what, int header_line) {
    const char c = peek();
    const std::string counts = std::to_string(done) + " of the " + std::to_string(total) + " " +
                               what + " declared at line " + std::to_string(header_line);
    if (c == '\0') fail(eof_line(), "truncated file: found only " + counts);
    if (marker_ && c == marker_)
      fail(line_, "fewer entries than the header says: section ends after " + counts);
  }

  /// A declared record count must be non-negative and fit the file (every record takes at
  /// least two bytes), so that a corrupt header cannot make us allocate without bound.
  void check_count(long long n, const char* what, int line) const {
    if (n < 0) fail(line, "negative " + std::string(what) + " count " + std::to_string(n));
    if (n > static_cast<long long>(text_.size() / 2))
      fail(line, "truncated file: the header declares " + std::to_string(n) + " " + what +
                     " but the file has only " + std::to_string(text_.size()) + " bytes");
  }

  /// Line number to blame at end of file: the last line that has any text.
  int eof_line() const {
    int n = 1;
    for (const char* q = text_.data(); q < end_; ++q) n += (*q == '\n');
    if (!text_.empty() && text_.back() == '\n') --n;
    return std::max(n, 1);
  }

 private:
  static bool is_blank(char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
  }
  std::string_view take() {
    const char* b = p_;
    while (p_ < end_ && !is_blank(*p_) && *p_ != '\n') ++p_;
    tok_line_ = line_;
    return {b, static_cast<size_t>(p_ - b)};
  }

  std::string path_;
  std::string text_;
  const char* p_ = nullptr;
  const char* end_ = nullptr;
  int line_ = 1;
  int tok_line_ = 1;
  char comment_;
  char marker_;
};

Reader open_reader(const std::string& path, char comment, char marker) {
  auto text = read_whole_file(path);
  if (!text) throw ParseFailure{Error{path, 0, "", "cannot open or read the file"}};
  return Reader(path, std::move(*text), comment, marker);
}

/// A parsed mesh before indices are resolved and checked, with where each tet came from.
struct RawTets {
  std::vector<std::array<long long, 4>> ids;  ///< vertex ids/tags as written in the file
  std::vector<int> lines;                     ///< 1-based line of each tet
  std::vector<long long> numbers;             ///< element number as written in the file
};

void add_tet(RawTets& raw, Reader& r, long long number) {
  std::array<long long, 4> t;
  for (int k = 0; k < 4; ++k) t[k] = r.int_in_line("tet vertex index");
  raw.ids.push_back(t);
  raw.lines.push_back(r.token_line());
  raw.numbers.push_back(number);
}

void check_vertex_count(const Reader& r, long long n, int line) {
  if (n < 4)
    r.fail(line, "fewer than 4 vertices: the file declares " + std::to_string(n) +
                     " (a tet mesh needs at least 4)");
}

Vec3 read_point(Reader& r, long long node_number, bool in_line) {
  Vec3 x;
  for (int k = 0; k < 3; ++k) {
    const char* what = "a coordinate";
    const std::string_view tok = in_line ? r.token_in_line(what) : r.token(what);
    x[k] = r.real(tok, what);
    if (!std::isfinite(x[k]))
      r.fail(r.token_line(), "node " + std::to_string(node_number) +
                                 " has a non-finite coordinate " + quote(tok));
  }
  return x;
}

/// Consecutive indices base, base+1, ... (TetGen, Vega): converts and range-checks.
std::vector<std::array<int, 4>> resolve_sequential(const Reader& r, const RawTets& raw,
                                                   long long base, long long n) {
  std::vector<std::array<int, 4>> tets(raw.ids.size());
  for (size_t e = 0; e < raw.ids.size(); ++e) {
    for (int k = 0; k < 4; ++k) {
      const long long v = raw.ids[e][k];
      if (v < base || v >= base + n)
        r.fail(raw.lines[e], "element " + std::to_string(raw.numbers[e]) + ": vertex index " +
                                 std::to_string(v) + " out of range [" + std::to_string(base) +
                                 ", " + std::to_string(base + n - 1) + "]");
      tets[e][k] = static_cast<int>(v - base);
    }
  }
  return tets;
}

/// Shared tail of every loader: no tets, degenerate tets (named by file element and line),
/// then the generic check/repair.
TetMesh finish(const Reader& elements, const RawTets& raw, Mat3X positions,
               std::vector<std::array<int, 4>> tets, const std::string& source,
               Warnings& warnings) {
  if (tets.empty()) elements.fail(elements.eof_line(), "the file contains no tetrahedra");
  TetMesh mesh;
  mesh.rest_positions = std::move(positions);
  mesh.tets = std::move(tets);
  mesh.source = source;
  if (auto z = find_zero_volume_tet(mesh)) {
    const auto& t = mesh.tets[*z];
    const Mat3X& x = mesh.rest_positions;
    const double v = signed_tet_volume(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3]));
    char buf[96];
    std::snprintf(buf, sizeof buf, " (|V| = %.3g < %.3g = 1e-12 * bbox_diag^3)", std::abs(v),
                  zero_volume_threshold(mesh));
    elements.fail(raw.lines[*z],
                  "element " + std::to_string(raw.numbers[*z]) + " has zero volume" + buf);
  }
  Status st = check_and_repair_tet_mesh(mesh, warnings);
  if (!st.ok()) {
    Error e = st.error();
    e.file = elements.path();
    throw ParseFailure{e};
  }
  return mesh;
}

// ---- TetGen ------------------------------------------------------------------------------

TetMesh load_tetgen(const std::string& given, Warnings& warnings) {
  fs::path node_path = given, ele_path = given;
  node_path.replace_extension(".node");
  ele_path.replace_extension(".ele");
  for (const fs::path& p : {node_path, ele_path}) {
    std::error_code ec;
    if (!fs::exists(p, ec))
      throw ParseFailure{Error{given, 0, "",
                               "TetGen mesh needs both .node and .ele files: " + p.string() +
                                   " not found"}};
  }

  // .node: "<#points> <dim> <#attributes> <boundary marker 0/1>", then
  // "<index> x y z [attributes] [marker]" per point.
  Reader nr = open_reader(node_path.string(), '#', 0);
  const long long n = nr.int_any("the node count");
  const int node_header = nr.token_line();
  const long long dim = nr.int_in_line("the dimension");
  if (dim != 3) nr.fail(node_header, "dimension " + std::to_string(dim) + " is not 3");
  nr.skip_line();  // attribute and marker counts: the extra columns are skipped per line
  check_vertex_count(nr, n, node_header);
  nr.check_count(n, "nodes", node_header);

  Mat3X positions(3, n);
  long long base = 0;
  for (long long i = 0; i < n; ++i) {
    nr.expect_record(i, n, "nodes", node_header);
    const long long idx = nr.int_any("a node index");
    if (i == 0) {
      if (idx != 0 && idx != 1)
        nr.fail(nr.token_line(), "first node index is " + std::to_string(idx) +
                                     "; TetGen indices must start at 0 or 1");
      base = idx;
    } else if (idx != base + i) {
      nr.fail(nr.token_line(), "node index " + std::to_string(idx) + " out of sequence (expected " +
                                   std::to_string(base + i) + ")");
    }
    positions.col(i) = read_point(nr, idx, true);
    nr.skip_line();
  }

  // .ele: "<#tets> <nodes per tet: 4 or 10> <#attributes>", then
  // "<index> v0 v1 v2 v3 [more nodes] [attributes]"; same index base as the .node file.
  Reader er = open_reader(ele_path.string(), '#', 0);
  const long long m = er.int_any("the tet count");
  const int ele_header = er.token_line();
  const long long per = er.int_in_line("the nodes per tet");
  if (per != 4 && per != 10)
    er.fail(ele_header, "nodes per tet is " + std::to_string(per) + "; expected 4 or 10");
  er.skip_line();
  er.check_count(m, "tets", ele_header);
  if (per == 10)
    warnings.push_back(ele_path.string() +
                       ": 10-node tets; only their 4 corner vertices are used");
  RawTets raw;
  raw.ids.reserve(m);
  for (long long e = 0; e < m; ++e) {
    er.expect_record(e, m, "tets", ele_header);
    const long long number = er.int_any("a tet index");
    add_tet(raw, er, number);
    // A 10-node tet's mid-edge nodes must be there too: a header that claims 10 on 4-node
    // lines is a wrong file, not a 4-node mesh.
    for (long long k = 4; k < per; ++k) er.int_in_line("a mid-edge node index (10-node tet)");
    er.skip_line();
  }
  auto tets = resolve_sequential(er, raw, base, n);
  return finish(er, raw, std::move(positions), std::move(tets), given, warnings);
}

// ---- VegaFEM .veg ------------------------------------------------------------------------

TetMesh load_veg(const std::string& path, Warnings& warnings) {
  Reader r = open_reader(path, '#', '*');
  std::optional<Mat3X> positions;
  long long n = 0;
  RawTets raw;
  int elements_line = 0;
  while (r.skip_space()) {
    const std::string_view tok = r.token("a keyword");
    const int line = r.token_line();
    if (tok.front() != '*') {  // content of a section we ignore (*MATERIAL, *SET, ...)
      r.skip_line();
      continue;
    }
    const std::string kw = lower(tok);
    if (kw == "*include") {
      r.fail(line, "*INCLUDE is not supported; inline the included file");
    } else if (kw == "*vertices") {
      if (positions) r.fail(line, "second *VERTICES section");
      r.skip_line();
      n = r.int_any("the vertex count");
      const int header = r.token_line();
      if (r.skip_inline_space()) {
        const long long dim = r.int_in_line("the dimension");
        if (dim != 3) r.fail(header, "dimension " + std::to_string(dim) + " is not 3");
      }
      r.skip_line();
      check_vertex_count(r, n, header);
      r.check_count(n, "vertices", header);
      positions.emplace(3, n);
      for (long long i = 0; i < n; ++i) {
        r.expect_record(i, n, "vertices", header);
        const long long idx = r.int_any("a vertex index");
        if (idx != i + 1)
          r.fail(r.token_line(), "vertex index " + std::to_string(idx) +
                                     " out of sequence (expected " + std::to_string(i + 1) +
                                     "; .veg vertices are numbered from 1)");
        positions->col(i) = read_point(r, idx, true);
        r.skip_line();
      }
    } else if (kw == "*elements") {
      if (elements_line) r.fail(line, "second *ELEMENTS section");
      elements_line = line;
      r.skip_line();
      const std::string_view type = r.token("the element type");
      if (lower(type) != "tet")
        r.fail(r.token_line(), "unsupported element type " + quote(type) + " (only TET)");
      r.skip_line();
      const long long m = r.int_any("the element count");
      const int header = r.token_line();
      const long long per = r.int_in_line("the nodes per element");
      if (per != 4) r.fail(header, "nodes per element is " + std::to_string(per) + "; TET needs 4");
      r.skip_line();
      r.check_count(m, "elements", header);
      raw.ids.reserve(m);
      for (long long e = 0; e < m; ++e) {
        r.expect_record(e, m, "elements", header);
        const long long number = r.int_any("an element index");
        add_tet(raw, r, number);
        r.skip_line();
      }
    } else {
      r.skip_line();  // *MATERIAL, *SET, *REGION, ...: not geometry
    }
  }
  if (!positions) r.fail(r.eof_line(), "no *VERTICES section");
  if (!elements_line) r.fail(r.eof_line(), "no *ELEMENTS section");
  auto tets = resolve_sequential(r, raw, 1, n);
  return finish(r, raw, std::move(*positions), std::move(tets), path, warnings);
}

// ---- Gmsh .msh -----------------------------------------------------------------------------

const char* gmsh_type_name(long long type) {
  switch (type) {
    case 1: return "2-node line";
    case 2: return "3-node triangle";
    case 3: return "4-node quadrangle";
    case 5: return "8-node hexahedron";
    case 6: return "6-node prism";
    case 7: return "5-node pyramid";
    case 8: return "3-node line";
    case 9: return "6-node triangle";
    case 11: return "10-node tetrahedron";
    case 15: return "1-node point";
    default: return nullptr;
  }
}

/// Gmsh node tag → 0-based column. Dense when tags are compact, hashed otherwise.
class TagMap {
 public:
  void build(const Reader& r, const std::vector<long long>& tags, const std::vector<int>& lines) {
    if (tags.empty()) return;
    lo_ = *std::min_element(tags.begin(), tags.end());
    const long long hi = *std::max_element(tags.begin(), tags.end());
    // Unsigned: the tags' span may not fit a long long (tags at both ends of its range).
    dense_ = static_cast<unsigned long long>(hi) - static_cast<unsigned long long>(lo_) <
             4 * static_cast<unsigned long long>(tags.size()) + 1024;
    if (dense_) dense_map_.assign(hi - lo_ + 1, -1);
    for (size_t i = 0; i < tags.size(); ++i) {
      bool fresh;
      if (dense_) {
        int& slot = dense_map_[tags[i] - lo_];
        fresh = slot < 0;
        slot = static_cast<int>(i);
      } else {
        fresh = sparse_map_.try_emplace(tags[i], static_cast<int>(i)).second;
      }
      if (!fresh) r.fail(lines[i], "duplicate node tag " + std::to_string(tags[i]));
    }
  }
  int find(long long tag) const {
    if (dense_) {
      if (tag < lo_ ||
          static_cast<unsigned long long>(tag) - static_cast<unsigned long long>(lo_) >= dense_map_.size())
        return -1;
      return dense_map_[tag - lo_];
    }
    auto it = sparse_map_.find(tag);
    return it == sparse_map_.end() ? -1 : it->second;
  }

 private:
  bool dense_ = true;
  long long lo_ = 0;
  std::vector<int> dense_map_;
  std::unordered_map<long long, int> sparse_map_;
};

struct MshState {
  int version = 0;  // 2 or 4
  std::vector<Vec3> points;
  std::vector<long long> tags;
  std::vector<int> node_lines;
  int nodes_line = 0;  // line of the $Nodes header, 0 if none yet
  RawTets raw;
  std::map<long long, long long> skipped;  // element type → count
};

void msh_expect_end(Reader& r, const char* end_marker) {
  const std::string_view tok = r.token(end_marker);
  if (tok != end_marker)
    r.fail(r.token_line(), "expected " + std::string(end_marker) + ", found " + quote(tok) +
                               " (more entries than the header says?)");
}

void msh_add_node(MshState& s, long long tag, int line) {
  s.tags.push_back(tag);
  s.node_lines.push_back(line);
}

void msh_nodes_v2(Reader& r, MshState& s) {
  const long long n = r.int_any("the node count");
  const int header = r.token_line();
  s.nodes_line = header;
  check_vertex_count(r, n, header);
  r.check_count(n, "nodes", header);
  r.skip_line();
  s.points.reserve(n);
  for (long long i = 0; i < n; ++i) {
    r.expect_record(i, n, "nodes", header);
    const long long tag = r.int_any("a node tag");
    const int line = r.token_line();
    s.points.push_back(read_point(r, tag, true));
    msh_add_node(s, tag, line);
    r.skip_line();
  }
}

void msh_nodes_v4(Reader& r, MshState& s) {
  // numEntityBlocks numNodes minNodeTag maxNodeTag; per block
  // "entityDim entityTag parametric numNodesInBlock", the block's tags, then its coordinates.
  const long long blocks = r.int_any("the node block count");
  const int header = r.token_line();
  s.nodes_line = header;
  const long long n = r.int_in_line("the node count");
  r.skip_line();
  check_vertex_count(r, n, header);
  r.check_count(n, "nodes", header);
  s.points.reserve(n);
  long long done = 0;
  for (long long b = 0; b < blocks; ++b) {
    r.expect_record(b, blocks, "node blocks", header);
    const long long dim = r.int_any("the entity dimension");
    r.int_in_line("the entity tag");
    const long long parametric = r.int_in_line("the parametric flag");
    const long long count = r.int_in_line("the block's node count");
    const int block_line = r.token_line();
    if (count < 0) r.fail(block_line, "negative node count in block");
    if (count > n - done)  // not done + count: a count near 2^63 would overflow
      r.fail(block_line, "node blocks hold more nodes than the " + std::to_string(n) +
                             " declared at line " + std::to_string(header));
    r.skip_line();
    const size_t first = s.tags.size();
    for (long long i = 0; i < count; ++i) {
      r.expect_record(done + i, n, "nodes", header);
      const long long tag = r.int_any("a node tag");
      msh_add_node(s, tag, r.token_line());
    }
    for (long long i = 0; i < count; ++i) {
      r.expect_record(done + i, n, "node coordinates", header);
      s.points.push_back(read_point(r, s.tags[first + i], false));
      // Parametric nodes carry u (curves), u v (surfaces) or u v w (volumes) after x y z.
      if (parametric)
        for (long long k = 0; k < dim; ++k) r.real_any("a parametric coordinate");
    }
    done += count;
  }
  if (done != n)
    r.fail(r.line(), "fewer entries than the header says: node blocks hold " +
                         std::to_string(done) + " of the " + std::to_string(n) +
                         " nodes declared at line " + std::to_string(header));
}

void msh_elements_v2(Reader& r, MshState& s) {
  const long long m = r.int_any("the element count");
  const int header = r.token_line();
  r.check_count(m, "elements", header);
  r.skip_line();
  for (long long e = 0; e < m; ++e) {
    r.expect_record(e, m, "elements", header);
    const long long number = r.int_any("an element number");
    const long long type = r.int_in_line("the element type");
    if (type == 4) {
      const long long ntags = r.int_in_line("the tag count");
      for (long long k = 0; k < ntags; ++k) r.int_in_line("an element tag");
      add_tet(s.raw, r, number);
    } else {
      ++s.skipped[type];
    }
    r.skip_line();
  }
}

void msh_elements_v4(Reader& r, MshState& s) {
  // numEntityBlocks numElements minTag maxTag; per block
  // "entityDim entityTag elementType numElementsInBlock", then "tag node..." per element.
  const long long blocks = r.int_any("the element block count");
  const int header = r.token_line();
  const long long m = r.int_in_line("the element count");
  r.check_count(m, "elements", header);
  r.skip_line();
  long long done = 0;
  for (long long b = 0; b < blocks; ++b) {
    r.expect_record(b, blocks, "element blocks", header);
    r.int_any("the entity dimension");
    r.int_in_line("the entity tag");
    const long long type = r.int_in_line("the element type");
    const long long count = r.int_in_line("the block's element count");
    const int block_line = r.token_line();
    if (count < 0) r.fail(block_line, "negative element count in block");
    if (count > m - done)  // not done + count: a count near 2^63 would overflow
      r.fail(block_line, "element blocks hold more elements than the " + std::to_string(m) +
                             " declared at line " + std::to_string(header));
    r.skip_line();
    for (long long i = 0; i < count; ++i) {
      r.expect_record(done + i, m, "elements", header);
      const long long number = r.int_any("an element tag");
      if (type == 4) add_tet(s.raw, r, number);
      r.skip_line();
    }
    if (type != 4 && count > 0) s.skipped[type] += count;
    done += count;
  }
  if (done != m)
    r.fail(r.line(), "fewer entries than the header says: element blocks hold " +
                         std::to_string(done) + " of the " + std::to_string(m) +
                         " elements declared at line " + std::to_string(header));
}

TetMesh load_msh(const std::string& path, Warnings& warnings) {
  Reader r = open_reader(path, 0, '$');
  MshState s;
  bool have_elements = false;
  while (r.skip_space()) {
    const std::string_view tok = r.token("a section");
    const int line = r.token_line();
    if (tok == "$MeshFormat") {
      r.skip_line();
      const std::string_view version = r.token("the format version");
      const std::string_view file_type = r.token_in_line("the file type");
      if (file_type != "0")
        r.fail(r.token_line(), "binary .msh not supported, re-save as ASCII");
      if (version == "4.1") {
        s.version = 4;
      } else if (version.size() >= 2 && version.substr(0, 2) == "2.") {
        s.version = 2;  // 2.0-2.2 share the ASCII node/element layout
      } else {
        r.fail(r.token_line(), "unsupported MSH version " + quote(version) +
                                   " (supported: 2.2 and 4.1 ASCII)");
      }
      r.skip_line();
      msh_expect_end(r, "$EndMeshFormat");
    } else if (tok == "$Nodes" || tok == "$Elements") {
      if (!s.version) r.fail(line, std::string(tok) + " before $MeshFormat");
      r.skip_line();
      if (tok == "$Nodes") {
        if (s.nodes_line) r.fail(line, "second $Nodes section");
        s.version == 4 ? msh_nodes_v4(r, s) : msh_nodes_v2(r, s);
        msh_expect_end(r, "$EndNodes");
      } else {
        if (have_elements) r.fail(line, "second $Elements section");
        have_elements = true;
        s.version == 4 ? msh_elements_v4(r, s) : msh_elements_v2(r, s);
        msh_expect_end(r, "$EndElements");
      }
    } else if (tok.front() == '$') {
      // Sections we do not need ($PhysicalNames, $Entities, $NodeData, ...): skip to $End<name>.
      if (!s.version && tok != "$Comments")
        r.fail(line, "not an ASCII Gmsh file: " + quote(tok) + " before $MeshFormat");
      const std::string end = "$End" + std::string(tok.substr(1));
      r.skip_line();
      bool closed = false;
      while (r.skip_space()) {
        const std::string_view t = r.token(end.c_str());
        r.skip_line();
        if (t == end) {
          closed = true;
          break;
        }
      }
      if (!closed)
        r.fail(r.eof_line(), "truncated file: section " + std::string(tok) + " at line " +
                                 std::to_string(line) + " has no " + end);
    } else {
      r.fail(line, s.version ? "unexpected " + quote(tok) + " outside a section"
                             : "not an ASCII Gmsh file: no $MeshFormat at the start");
    }
  }
  if (!s.version) r.fail(r.eof_line(), "not a Gmsh file: no $MeshFormat section");
  if (!s.nodes_line) r.fail(r.eof_line(), "no $Nodes section");
  if (!have_elements) r.fail(r.eof_line(), "no $Elements section");

  TagMap map;
  map.build(r, s.tags, s.node_lines);
  std::vector<std::array<int, 4>> tets(s.raw.ids.size());
  for (size_t e = 0; e < tets.size(); ++e) {
    for (int k = 0; k < 4; ++k) {
      const int v = map.find(s.raw.ids[e][k]);
      if (v < 0)
        r.fail(s.raw.lines[e], "element " + std::to_string(s.raw.numbers[e]) + ": node tag " +
                                   std::to_string(s.raw.ids[e][k]) +
                                   " out of range (not in $Nodes)");
      tets[e][k] = v;
    }
  }
  if (!s.skipped.empty()) {
    long long total = 0;
    std::string detail;
    for (const auto& [type, count] : s.skipped) {
      total += count;
      if (!detail.empty()) detail += ", ";
      const char* name = gmsh_type_name(type);
      detail += std::to_string(count) + " of type " + std::to_string(type);
      if (name) detail += std::string(" (") + name + ")";
    }
    warnings.push_back(path + ": skipped " + std::to_string(total) +
                       " non-tetrahedral elements: " + detail +
                       "; only 4-node tetrahedra (type 4) are kept");
  }
  Mat3X positions(3, static_cast<Eigen::Index>(s.points.size()));
  for (size_t i = 0; i < s.points.size(); ++i) positions.col(i) = s.points[i];
  return finish(r, s.raw, std::move(positions), std::move(tets), path, warnings);
}

// ---- writing ---------------------------------------------------------------------------------

void append_double(std::string& out, double v) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);  // shortest round-trip form
  out.append(buf, res.ptr);
}

void append_int(std::string& out, long long v) {
  char buf[24];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, res.ptr);
}

}  // namespace
}  // namespace detail

Result<TetMesh> load_tet_mesh(const std::string& path, Warnings& warnings, const LoadLimits& limits) {
  const std::string ext = detail::lower(std::filesystem::path(path).extension().string());
  // Collect into a local list so a failed load leaves the caller's warnings untouched.
  Warnings local;
  try {
    TetMesh mesh;
    if (ext == ".msh") {
      mesh = detail::load_msh(path, local);
    } else if (ext == ".node" || ext == ".ele") {
      mesh = detail::load_tetgen(path, local);
    } else if (ext == ".veg") {
      mesh = detail::load_veg(path, local);
    } else {
      return Error{path, 0, "",
                   "unknown mesh file extension '" + ext +
                       "' (supported: .msh, .node/.ele, .veg)"};
    }
    // The readers bound every declared count by the file's size; the limits bound the body.
    if (mesh.vertex_count() > limits.max_vertices || mesh.tet_count() > limits.max_tets)
      return Error{path, 0, "",
                   std::to_string(mesh.vertex_count()) + " vertices and " + std::to_string(mesh.tet_count()) +
                       " tets exceed the limits (LoadLimits: " + std::to_string(limits.max_vertices) +
                       " vertices, " + std::to_string(limits.max_tets) + " tets)"};
    warnings.insert(warnings.end(), local.begin(), local.end());
    return mesh;
  } catch (const detail::ParseFailure& f) {
    return f.error;
  } catch (const std::bad_alloc&) {
    return Error{path, 0, "", "out of memory while loading the mesh"};
  }
}

Status save_tet_mesh_msh(const TetMesh& mesh, const std::string& path) {
  const long long n = mesh.vertex_count();
  const long long m = mesh.tet_count();
  if (auto bad = detail::find_bad_vertex_index(mesh))
    return Error{path, 0, "",
                 "cannot save: tet " + std::to_string(bad->first) + " has vertex index " +
                     std::to_string(bad->second) + " out of range"};
  std::string out;
  out.reserve(static_cast<size_t>(n) * 64 + static_cast<size_t>(m) * 40 + 512);
  out += "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n";
  // One volume entity so Gmsh itself can open the file; its bounding box comes first.
  out += "$Entities\n0 0 0 1\n1";
  const Vec3 lo = n ? Vec3(mesh.rest_positions.rowwise().minCoeff()) : Vec3::Zero();
  const Vec3 hi = n ? Vec3(mesh.rest_positions.rowwise().maxCoeff()) : Vec3::Zero();
  for (int k = 0; k < 3; ++k) out += ' ', detail::append_double(out, lo[k]);
  for (int k = 0; k < 3; ++k) out += ' ', detail::append_double(out, hi[k]);
  out += " 0 0\n$EndEntities\n";
  out += "$Nodes\n1 ";
  detail::append_int(out, n);
  out += " 1 ";
  detail::append_int(out, n);
  out += "\n3 1 0 ";
  detail::append_int(out, n);
  out += '\n';
  for (long long i = 1; i <= n; ++i) detail::append_int(out, i), out += '\n';
  for (long long i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      if (k) out += ' ';
      detail::append_double(out, mesh.rest_positions(k, i));
    }
    out += '\n';
  }
  out += "$EndNodes\n$Elements\n1 ";
  detail::append_int(out, m);
  out += " 1 ";
  detail::append_int(out, m);
  out += "\n3 1 4 ";
  detail::append_int(out, m);
  out += '\n';
  for (long long e = 0; e < m; ++e) {
    detail::append_int(out, e + 1);
    for (int v : mesh.tets[e]) out += ' ', detail::append_int(out, v + 1);
    out += '\n';
  }
  out += "$EndElements\n";

  return write_file_atomic(path, out);
}

}  // namespace quilt
