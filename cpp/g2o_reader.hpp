// Reader of g2o / TORO pose-graph text (shonan_gtsam/io.py documents the lines read).
//
// One pass over the bytes, no copy of a line or a token: each data line is tokenized, its
// vertex ids read as strict non-negative ASCII integers below 2^63, its numbers with
// std::from_chars (finite only), and its pose and information turned into the arrays the
// Python side returns: rotations (quaternions normalized within a tolerance, TORO's
// Rz(yaw) Ry(pitch) Rx(roll), 2D angles), information in GTSAM's [rotation, translation]
// order with a positive-definite rotation block. Parsing stops at the first malformed line
// and reports its 1-based number and the reason.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>
#include <system_error>
#include <unordered_set>
#include <vector>

namespace shonan::g2o {

struct TagSpec {
  std::string_view name;
  int ids;             // vertex ids after the tag
  int pose;            // pose values after the ids
  int information;     // upper-triangular information entries after the pose
  bool optional_info;  // the line may end after the pose (no information block)
  int d;               // rotation dimension (0: FIX, any)
  char kind;           // 'v' vertex, 'e' edge, 'f' FIX
};

inline constexpr std::array<TagSpec, 7> kTags = {{
    {"VERTEX_SE2", 1, 3, 0, false, 2, 'v'},
    {"VERTEX_SE3:QUAT", 1, 7, 0, false, 3, 'v'},
    {"VERTEX3", 1, 6, 0, false, 3, 'v'},
    {"EDGE_SE2", 2, 3, 6, true, 2, 'e'},
    {"EDGE_SE3:QUAT", 2, 7, 21, true, 3, 'e'},
    {"EDGE3", 2, 6, 21, false, 3, 'e'},
    {"FIX", 1, 0, 0, false, 0, 'f'},
}};
inline constexpr int kEdgeWidth = 28;  // widest edge: 7 pose values + 21 information entries
inline constexpr std::size_t kMaxTokens = 31;  // tag + the most fields of any tag

// Quaternions whose norm differs from 1 by more than this are rejected; closer ones are
// normalized (files print them to ~6 digits).
inline constexpr double kQuaternionTolerance = 1e-3;

// The row-major rotation matrix R of a unit quaternion q = (x, y, z, w) (Hamilton, w the
// scalar, as g2o, gtsam and Eigen): R = (w^2 - v.v) I + 2 v v^T + 2 w [v]x for v = (x, y, z),
// with w^2 = 1 - v.v on the diagonal. The one quaternion-to-matrix conversion of the package
// (shonan_gtsam.so.quaternions_to_rotations binds it).
inline void quaternion_rotation(const double q[4], double R[9]) {
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  const double rows[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                          2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                          2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)};
  std::copy(rows, rows + 9, R);
}

struct Records {
  int d = 0;  // 0 until a vertex or edge line is read; then every record has this d
  // edges, in file order
  std::vector<std::int64_t> edge_ids, edge_line;  // ids: 2 per edge
  std::vector<double> edge_rotation;               // d x d per edge, row-major
  std::vector<double> edge_translation;            // d per edge
  std::vector<double> edge_information;            // k x k per edge (k = 3 or 6), GTSAM order
  std::vector<double> edge_quaternion_norm;        // NaN for lines without a quaternion
  std::vector<std::uint8_t> edge_has_information;  // 0: no block on the line (identity)
  // vertices, in file order
  std::vector<std::int64_t> vertex_id, vertex_line;
  std::vector<double> vertex_rotation, vertex_translation;
  std::vector<std::int64_t> fix_id, fix_line;
  std::unordered_set<std::int64_t> vertices_seen;  // to reject a vertex declared twice
  std::int64_t error_line = 0;
  std::string error;  // empty: the whole text parsed

  // Room for `lines` edges of the widest kind (3D), so that no array grows while parsing.
  void reserve(std::size_t lines) {
    edge_ids.reserve(2 * lines);
    edge_line.reserve(lines);
    edge_rotation.reserve(9 * lines);
    edge_translation.reserve(3 * lines);
    edge_information.reserve(36 * lines);
    edge_quaternion_norm.reserve(lines);
    edge_has_information.reserve(lines);
  }
};

// kappa = r / tr(A^{-1}) of a symmetric r x r block (r = 1 or 3, row-major): the precision of
// the mean rotation variance, 1/sigma^2 for an isotropic model. NaN when the block is not
// numerically positive definite or the trace of its inverse overflows.
//
// Closed form from the LDL^T pivots of A / s, s = max_a |A_aa| (no inverse, no overflow):
// tr(A^{-1}) = sum_j ||row_j(L^{-1})||^2 / d_j, a sum of positive terms. A pivot is at most its
// diagonal entry, so no overflow or NaN makes a pivot positive. Since lambda_min >= kappa / r,
// only nearly singular blocks (kappa < 1e-8 r s) need their eigenvalues, which must be > 0.
inline double rotation_precision(const double* a, int r) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (r == 1) return a[0] > 0 && std::isfinite(1 / a[0]) ? a[0] : nan;
  const double s = std::max({std::abs(a[0]), std::abs(a[4]), std::abs(a[8])});
  const double a00 = a[0] / s, a01 = a[1] / s, a02 = a[2] / s, a11 = a[4] / s, a12 = a[5] / s,
               a22 = a[8] / s;
  const double l10 = a01 / a00, l20 = a02 / a00;
  const double d1 = a11 - l10 * a01;
  const double l21 = (a12 - l20 * a01) / d1;
  const double d2 = a22 - l20 * a02 - l21 * l21 * d1;
  const double m = l10 * l21 - l20;
  const double trace = 1 / a00 + (1 + l10 * l10) / d1 + (1 + l21 * l21 + m * m) / d2;
  const double kappa = s * (3 / trace);
  if (!(a00 > 0 && d1 > 0 && d2 > 0 && kappa > 0 && std::isfinite(kappa) && std::isfinite(3 / kappa)))
    return nan;
  if (kappa < 1e-8 * 3 * s) {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> A(a);
    if (!(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(A, Eigen::EigenvaluesOnly).eigenvalues()(0) > 0))
      return nan;
  }
  return kappa;
}

namespace detail {

// Python's str.split() whitespace among single bytes: ' ', \t, \r, \v, \f and 0x1c-0x1f.
inline constexpr std::array<bool, 256> kSpace = [] {
  std::array<bool, 256> table{};
  for (const unsigned char c : {' ', '\t', '\r', '\v', '\f', '\x1c', '\x1d', '\x1e', '\x1f'})
    table[c] = true;
  return table;
}();

inline bool is_space(unsigned char c) { return kSpace[c]; }

// Why a line is not UTF-8 (the reasons of Python's decoder), or nullptr when it is.
inline const char* utf8_error(std::string_view s, bool at_end_of_text) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  const auto* end = p + s.size();
  for (std::uint64_t word; end - p >= 8; p += 8) {  // ASCII fast path, 8 bytes at a time
    std::memcpy(&word, p, 8);
    if (word & 0x8080808080808080ull) break;
  }
  while (p < end) {
    const unsigned c = *p;
    if (c < 0x80) { ++p; continue; }
    int extra;
    unsigned low = 0x80, high = 0xBF;  // range of the first continuation byte
    if (c >= 0xC2 && c <= 0xDF) extra = 1;
    else if (c >= 0xE0 && c <= 0xEF) {
      extra = 2;
      if (c == 0xE0) low = 0xA0;
      if (c == 0xED) high = 0x9F;  // no surrogates
    } else if (c >= 0xF0 && c <= 0xF4) {
      extra = 3;
      if (c == 0xF0) low = 0x90;
      if (c == 0xF4) high = 0x8F;  // nothing above U+10FFFF
    } else {
      return "invalid start byte";
    }
    for (int k = 1; k <= extra; ++k) {
      if (p + k >= end) return at_end_of_text ? "unexpected end of data" : "invalid continuation byte";
      const unsigned b = p[k];
      if (b < (k == 1 ? low : 0x80u) || b > (k == 1 ? high : 0xBFu)) return "invalid continuation byte";
    }
    p += extra + 1;
  }
  return nullptr;
}

// A token for a message: quoted as Python's repr would, control bytes escaped, cut after 40
// bytes (a 100 MB token must not become a 100 MB message).
inline std::string quoted(std::string_view token) {
  constexpr std::size_t limit = 40;
  std::string out = "'";
  std::size_t k = 0;
  for (; k < token.size() && k < limit; ++k) {
    const auto c = static_cast<unsigned char>(token[k]);
    if (c == '\\' || c == '\'') { out += '\\'; out += static_cast<char>(c); }
    else if (c < 0x20 || c == 0x7f) {
      static const char* hex = "0123456789abcdef";
      out += "\\x"; out += hex[c >> 4]; out += hex[c & 15];
    } else out += static_cast<char>(c);
  }
  if (k < token.size()) {
    while (k > 0 && (static_cast<unsigned char>(token[k]) & 0xC0) == 0x80) {  // whole characters
      --k;
      out.pop_back();
    }
    out += "...";
  }
  return out + "'";
}

// Clinger's fast path for the common short decimals ("0", "-0.0125663", "1.5e-3"): at most
// 15 digits and a decimal exponent within 22 make both the digits and the power of ten
// exact doubles, so one IEEE multiplication or division rounds correctly. false: not such a
// number (parse_double then asks std::from_chars, which decides).
inline bool parse_short_decimal(const char* p, const char* last, double& value) {
  static constexpr double kPowers[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                       1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                       1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const bool negative = p != last && *p == '-';
  p += negative;
  std::uint64_t mantissa = 0;
  int digits = 0, exponent = 0;
  for (; p != last && *p >= '0' && *p <= '9'; ++p, ++digits) mantissa = 10 * mantissa + (*p - '0');
  if (p != last && *p == '.')
    for (++p; p != last && *p >= '0' && *p <= '9'; ++p, ++digits, --exponent)
      mantissa = 10 * mantissa + (*p - '0');
  if (digits == 0 || digits > 15) return false;
  if (p != last && (*p == 'e' || *p == 'E')) {
    ++p;
    const bool minus = p != last && *p == '-';
    p += (p != last && (*p == '-' || *p == '+'));
    int e = 0, e_digits = 0;
    for (; p != last && *p >= '0' && *p <= '9' && e_digits < 4; ++p, ++e_digits) e = 10 * e + (*p - '0');
    if (e_digits == 0) return false;
    exponent += minus ? -e : e;
  }
  if (p != last || exponent < -22 || exponent > 22) return false;
  const double m = static_cast<double>(mantissa);
  value = exponent < 0 ? m / kPowers[-exponent] : m * kPowers[exponent];
  if (negative) value = -value;
  return true;
}

// A number as Python's float() reads ASCII text: optional sign, decimal or scientific
// notation, inf / infinity / nan; values beyond the double range become +-inf or 0
// (as strtod). No hexadecimal, no digit separators, no NaN payloads.
inline bool parse_double(std::string_view token, double& value) {
  const char* first = token.data();
  const char* last = first + token.size();
  if (first != last && *first == '+') {
    ++first;
    if (first == last || *first == '-' || *first == '+') return false;
  }
  if (parse_short_decimal(first, last, value)) return true;
  const auto [ptr, ec] = std::from_chars(first, last, value, std::chars_format::general);
  if (ec == std::errc::invalid_argument || ptr != last) return false;
  if (std::isnan(value) && std::memchr(first, '(', last - first) != nullptr) return false;
  if (ec == std::errc::result_out_of_range) value = std::strtod(std::string(first, last).c_str(), nullptr);
  return true;
}

struct LineParser {
  Records& out;
  std::int64_t number;
  std::string_view tag;

  bool fail(const std::string& reason) {
    out.error_line = number;
    out.error = reason;
    return false;
  }

  bool id(std::string_view token, std::int64_t& value) {
    const bool negative = !token.empty() && token[0] == '-';
    const std::string_view digits = token.substr(negative ? 1 : 0);
    bool ok = !digits.empty();
    for (const char c : digits) ok = ok && c >= '0' && c <= '9';
    if (!ok) return fail(std::string(tag) + ": vertex id " + quoted(token) + " is not an integer");
    if (negative) return fail_id(token, " is negative");
    value = 0;
    for (const char c : digits) {
      const int digit = c - '0';
      if (value > (std::numeric_limits<std::int64_t>::max() - digit) / 10)
        return fail_id(token, " does not fit a 64-bit signed key");
      value = 10 * value + digit;
    }
    return true;
  }

  // An id of ASCII digits (and a sign), shown unquoted, as a number, cut after 40 digits.
  bool fail_id(std::string_view token, const char* reason) {
    const std::string shown = token.size() > 40 ? std::string(token.substr(0, 40)) + "..."
                                                : std::string(token);
    return fail(std::string(tag) + ": vertex id " + shown + reason);
  }

  bool numbers(const std::string_view* tokens, int count, double* values) {
    for (int k = 0; k < count; ++k)
      if (!parse_double(tokens[k], values[k]))
        return fail(std::string(tag) + ": non-numeric value " + quoted(tokens[k]));
    for (int k = 0; k < count; ++k)
      if (!std::isfinite(values[k])) return fail(std::string(tag) + ": NaN or infinite value");
    return true;
  }
};

inline int tag_code(std::string_view tag) {
  for (std::size_t k = 0; k < kTags.size(); ++k)
    if (kTags[k].name == tag) return static_cast<int>(k);
  return -1;
}

// Splits a line into at most kMaxTokens tokens; returns the number of tokens (all counted).
inline std::size_t split(std::string_view line, std::array<std::string_view, kMaxTokens>& tokens) {
  std::size_t count = 0, k = 0;
  const std::size_t n = line.size();
  while (k < n) {
    while (k < n && is_space(static_cast<unsigned char>(line[k]))) ++k;
    if (k == n) break;
    const std::size_t start = k;
    while (k < n && !is_space(static_cast<unsigned char>(line[k]))) ++k;
    if (count < kMaxTokens) tokens[count] = line.substr(start, k - start);
    ++count;
  }
  return count;
}

// Parses one line into `out`; false (with out.error set) when it is malformed.
inline bool parse_line(std::string_view line, std::int64_t number, bool last, Records& out) {
  if (const char* reason = utf8_error(line, last))
    return LineParser{out, number, ""}.fail(std::string("not UTF-8 text (") + reason + ")");
  std::array<std::string_view, kMaxTokens> tokens;
  const std::size_t count = split(line, tokens);
  if (count == 0 || tokens[0][0] == '#') return true;
  const int code = tag_code(tokens[0]);
  LineParser parser{out, number, tokens[0]};
  if (code < 0) return parser.fail("unknown tag " + quoted(tokens[0]));
  const TagSpec& spec = kTags[code];
  const std::size_t fields = count - 1;
  const std::size_t full = spec.ids + spec.pose + spec.information;
  const std::size_t bare = spec.ids + spec.pose;
  const bool has_information = fields == full && spec.information > 0;
  if (fields != full && !(spec.optional_info && fields == bare)) {
    std::string reason = std::string(spec.name) + " needs " + std::to_string(full) +
                         " fields, found " + std::to_string(fields);
    if (spec.optional_info) reason += " (or " + std::to_string(bare) + " without information)";
    return parser.fail(reason);
  }
  if (spec.kind == 'f') {
    std::int64_t id;
    if (!parser.id(tokens[1], id)) return false;
    out.fix_id.push_back(id);
    out.fix_line.push_back(number);
    return true;
  }
  if (out.d != 0 && out.d != spec.d)
    return parser.fail(std::string(spec.name) + " is " + std::to_string(spec.d) +
                       "D but earlier lines are " + std::to_string(out.d) + "D");
  out.d = spec.d;
  std::int64_t ids[2];
  for (int k = 0; k < spec.ids; ++k)
    if (!parser.id(tokens[1 + k], ids[k])) return false;
  double v[kEdgeWidth];
  if (!parser.numbers(tokens.data() + 1 + spec.ids, static_cast<int>(fields) - spec.ids, v))
    return false;
  const int d = spec.d;
  double R[9], norm = std::numeric_limits<double>::quiet_NaN();
  if (spec.name.back() == '2') {  // SE2: x y theta
    const double c = std::cos(v[2]), s = std::sin(v[2]);
    R[0] = c; R[1] = -s; R[2] = s; R[3] = c;
  } else if (spec.name.back() == '3') {  // TORO: x y z roll pitch yaw, Rz(yaw) Ry(pitch) Rx(roll)
    const double cr = std::cos(v[3]), sr = std::sin(v[3]), cp = std::cos(v[4]), sp = std::sin(v[4]),
                 cy = std::cos(v[5]), sy = std::sin(v[5]);
    const double rows[9] = {cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                            -sp,     cp * sr,                cp * cr};
    std::copy(rows, rows + 9, R);
  } else {  // quaternion x y z qx qy qz qw (Hamilton, as g2o and gtsam)
    norm = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
    if (!(std::abs(norm - 1.0) <= kQuaternionTolerance)) {
      char reason[160];
      std::snprintf(reason, sizeof reason, ": quaternion norm %.6g is not 1 (tolerance %g)", norm,
                    kQuaternionTolerance);
      return parser.fail(std::string(spec.name) + reason);
    }
    const double q[4] = {v[3] / norm, v[4] / norm, v[5] / norm, v[6] / norm};
    quaternion_rotation(q, R);
  }
  if (spec.kind == 'v') {
    if (!out.vertices_seen.insert(ids[0]).second)
      return parser.fail("vertex " + std::to_string(ids[0]) + " is declared twice");
    out.vertex_id.push_back(ids[0]);
    out.vertex_line.push_back(number);
    out.vertex_rotation.insert(out.vertex_rotation.end(), R, R + d * d);
    out.vertex_translation.insert(out.vertex_translation.end(), v, v + d);
    return true;
  }
  if (ids[0] == ids[1]) return parser.fail("self-loop on vertex " + std::to_string(ids[0]));
  const int k = d == 2 ? 3 : 6, r = d == 2 ? 1 : 3;
  const std::size_t start = out.edge_information.size();
  out.edge_information.resize(start + k * k, 0.0);
  double* info = out.edge_information.data() + start;
  if (has_information) {
    // GTSAM entry (a, b) is the file's entry (perm[a], perm[b]) of its upper triangle
    static constexpr int kSE2[3] = {2, 0, 1}, kSE3[6] = {3, 4, 5, 0, 1, 2}, kTORO[6] = {0, 1, 2, 3, 4, 5};
    const int* perm = d == 2 ? kSE2 : spec.name == "EDGE3" ? kTORO : kSE3;
    const double* upper = v + spec.pose;
    for (int a = 0; a < k; ++a)
      for (int b = 0; b < k; ++b) {
        const int i = std::min(perm[a], perm[b]), j = std::max(perm[a], perm[b]);
        info[a * k + b] = upper[i * k - i * (i - 1) / 2 + (j - i)];
      }
    double block[9];
    for (int a = 0; a < r; ++a)
      for (int b = 0; b < r; ++b) block[a * r + b] = info[a * k + b];
    if (std::isnan(rotation_precision(block, r))) {
      double lowest = block[0];
      if (r == 3)
        lowest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(
                     Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(block),
                     Eigen::EigenvaluesOnly).eigenvalues()(0);
      char reason[160];
      std::snprintf(reason, sizeof reason,
                    ": rotation information must be positive definite and invertible "
                    "(eigenvalue %.3g)", lowest);
      out.edge_information.resize(start);
      return parser.fail(std::string(spec.name) + reason);
    }
  } else {
    for (int a = 0; a < k; ++a) info[a * k + a] = 1.0;
  }
  out.edge_ids.insert(out.edge_ids.end(), ids, ids + 2);
  out.edge_line.push_back(number);
  out.edge_rotation.insert(out.edge_rotation.end(), R, R + d * d);
  out.edge_translation.insert(out.edge_translation.end(), v, v + d);
  out.edge_quaternion_norm.push_back(norm);
  out.edge_has_information.push_back(has_information ? 1 : 0);
  return true;
}

}  // namespace detail

// Lines parsed between two calls of parse's `interrupted` (a few milliseconds).
inline constexpr std::int64_t kPollLines = std::int64_t{1} << 16;

// Parses a whole pose-graph text (a leading UTF-8 byte-order mark is skipped). Lines end at
// '\n'; tokens are separated by ASCII whitespace; '#' starts a comment line. Every
// kPollLines lines it calls `interrupted()` (e.g. a check for Ctrl-C) and stops, returning
// the records so far, when that returns true.
template <class Interrupted>
Records parse(std::string_view text, Interrupted&& interrupted) {
  Records out;
  out.reserve(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1);
  std::size_t pos = text.substr(0, 3) == "\xEF\xBB\xBF" ? 3 : 0;
  for (std::int64_t number = 1; pos < text.size(); ++number) {
    if (number % kPollLines == 0 && interrupted()) break;
    std::size_t end = text.find('\n', pos);
    const bool last = end == std::string_view::npos;
    if (last) end = text.size();
    if (!detail::parse_line(text.substr(pos, end - pos), number, last, out)) break;
    pos = end + 1;
  }
  return out;
}

inline Records parse(std::string_view text) {
  return parse(text, [] { return false; });
}

}  // namespace shonan::g2o
