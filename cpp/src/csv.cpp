// Exact "%.*g" formatting of doubles for the numeric CSV writer (see adaptarm/csv.hpp).
#include "adaptarm/csv.hpp"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>

namespace adaptarm {

namespace {

constexpr double kPow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                               1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
constexpr std::uint64_t kPow10Int[17] = {1ULL,
                                         10ULL,
                                         100ULL,
                                         1000ULL,
                                         10000ULL,
                                         100000ULL,
                                         1000000ULL,
                                         10000000ULL,
                                         100000000ULL,
                                         1000000000ULL,
                                         10000000000ULL,
                                         100000000000ULL,
                                         1000000000000ULL,
                                         10000000000000ULL,
                                         100000000000000ULL,
                                         1000000000000000ULL,
                                         10000000000000000ULL};
constexpr int kMaxFastPrecision = 15;  // n + 0.5 stays exact (n < 10^15 < 2^52)
constexpr int kMaxPow = 22;            // 10^22 is the largest power of ten a double holds exactly

/// The exact sign of a * 10^k - c (p = 10^|k|): one fused rounding keeps the sign, and the
/// difference is far from underflow for the operands used here.
double scaled_minus(double a, double p, int k, double c) { return k >= 0 ? std::fma(a, p, -c) : std::fma(-c, p, a); }

/// a * 10^k rounded to the nearest integer, ties to even, exactly (|k| <= 22, a normal). Exact
/// while the result is below 2^50; a larger one (a first guess of the exponent too low) only has
/// to compare at least 10^P, which it does.
std::int64_t round_scaled(double a, int k) {
  const double p = kPow10[k >= 0 ? k : -k];
  const double y = k >= 0 ? a * p : a / p;  // within 2^-3 of the exact value below 2^50
  if (!(y < 0x1p62)) return INT64_MAX;
  std::int64_t n = static_cast<std::int64_t>(y + 0.5);  // within one of the exact value
  const double up = scaled_minus(a, p, k, static_cast<double>(n) + 0.5);
  if (up > 0.0 || (up == 0.0 && (n & 1))) return n + 1;
  if (up == 0.0) return n;
  const double down = scaled_minus(a, p, k, static_cast<double>(n) - 0.5);
  if (down < 0.0 || (down == 0.0 && (n & 1))) return n - 1;
  return n;
}

/// The P significant digits of a (> 0, normal) and its decimal exponent, or false when a is out
/// of the fast path's reach.
bool fast_digits(double a, int P, std::uint64_t& digits, int& exponent) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &a, sizeof bits);
  const int e2 = static_cast<int>(bits >> 52) - 1023;  // a in [2^e2, 2^(e2 + 1))
  int X = (e2 * 78913) >> 18;                          // floor(e2 log10 2): within one of log10(a)
  const auto lo = static_cast<std::int64_t>(kPow10Int[P - 1]);
  const auto hi = static_cast<std::int64_t>(kPow10Int[P]);
  for (int tries = 0; tries < 3; ++tries) {
    const int k = P - 1 - X;
    if (k > kMaxPow || k < -kMaxPow) return false;
    const std::int64_t n = round_scaled(a, k);
    if (n >= hi) {
      ++X;
    } else if (n < lo) {
      --X;
    } else {
      digits = static_cast<std::uint64_t>(n);
      exponent = X;
      return true;
    }
  }
  return false;
}

/// printf's "%g" layout of the P digits `digits` (a P-digit integer) times 10^(X - P + 1).
char* layout_g(char* out, std::uint64_t digits, int X, int P) {
  char d[kMaxFastPrecision];
  for (int i = P - 1; i >= 0; --i) {
    d[i] = static_cast<char>('0' + digits % 10);
    digits /= 10;
  }
  int m = P;  // significant digits once trailing zeros go (no '#' flag)
  while (m > 1 && d[m - 1] == '0') --m;
  if (X < -4 || X >= P) {
    *out++ = d[0];
    if (m > 1) {
      *out++ = '.';
      std::memcpy(out, d + 1, m - 1);
      out += m - 1;
    }
    *out++ = 'e';
    *out++ = X < 0 ? '-' : '+';
    const int ax = X < 0 ? -X : X;
    if (ax >= 100) *out++ = static_cast<char>('0' + ax / 100);
    *out++ = static_cast<char>('0' + ax / 10 % 10);
    *out++ = static_cast<char>('0' + ax % 10);
    return out;
  }
  if (X < 0) {
    *out++ = '0';
    *out++ = '.';
    for (int i = 0; i < -X - 1; ++i) *out++ = '0';
    std::memcpy(out, d, m);
    return out + m;
  }
  const int whole = X + 1;  // digits before the point (whole <= P)
  std::memcpy(out, d, whole);
  out += whole;
  if (m > whole) {
    *out++ = '.';
    std::memcpy(out, d + whole, m - whole);
    out += m - whole;
  }
  return out;
}

}  // namespace

char* format_g(char* out, double x, int precision) {
  const int P = precision == 0 ? 1 : precision;
  if (std::isnan(x)) {  // Python: "nan" for every NaN, whatever its sign bit
    std::memcpy(out, "nan", 3);
    return out + 3;
  }
  if (std::isinf(x) || x == 0.0) {
    const char* s = std::isinf(x) ? "inf" : "0";
    if (std::signbit(x)) *out++ = '-';
    const std::size_t len = std::strlen(s);
    std::memcpy(out, s, len);
    return out + len;
  }
  std::uint64_t digits = 0;
  int exponent = 0;
  if (P <= kMaxFastPrecision && std::isnormal(x) && fast_digits(std::fabs(x), P, digits, exponent)) {
    if (x < 0) *out++ = '-';
    return layout_g(out, digits, exponent, P);
  }
  return std::to_chars(out, out + max_cell_chars(P), x, std::chars_format::general, P).ptr;
}

std::string csv_rows(const std::vector<CsvBlock>& blocks, std::size_t rows, int precision) {
  if (precision < 0 || precision > kMaxCsvPrecision)
    throw std::invalid_argument("precision must be in [0, " + std::to_string(kMaxCsvPrecision) + "]");
  std::size_t cols = 0;
  for (const CsvBlock& b : blocks) cols += b.cols;
  std::string text(rows * (cols * (max_cell_chars(precision) + 1) + 1), '\0');
  char* out = text.data();
  for (std::size_t r = 0; r < rows; ++r) {
    char* line = out;
    for (const CsvBlock& b : blocks) {
      const double* row = b.data + static_cast<std::ptrdiff_t>(r) * b.row_stride;
      for (std::size_t c = 0; c < b.cols; ++c) {
        out = format_g(out, row[static_cast<std::ptrdiff_t>(c) * b.col_stride], precision);
        *out++ = ',';
      }
    }
    if (out == line) *out++ = ',';  // no columns: savetxt still ends the (empty) line
    out[-1] = '\n';                 // the last separator becomes the line end
  }
  text.resize(static_cast<std::size_t>(out - text.data()));
  return text;
}

}  // namespace adaptarm
