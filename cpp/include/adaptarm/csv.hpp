// Numeric CSV text, byte for byte what Python writes with "%.<precision>g" % x.
//
// Python's printf-style "g" is C's printf "%.*g" (correctly rounded, ties to even, exponent of
// at least two digits) except for NaN, which Python writes "nan" whatever its sign bit. The
// formatter here is exact: normal numbers whose decimal exponent is within reach of the exactly
// representable powers of ten (10^0..10^22) are rounded with an exact integer/FMA test, every
// other number goes through std::to_chars(general, precision), which the standard specifies as
// printf "%.*g".
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace adaptarm {

/// The largest precision format_g accepts.
constexpr int kMaxCsvPrecision = 40;

/// An upper bound of the characters of one cell of format_g: a sign, P digits, a point and
/// "e-308" in the exponent style, or "-0.000" before the P digits in the fixed one (P + 7).
constexpr std::size_t max_cell_chars(int precision) {
  return static_cast<std::size_t>(precision == 0 ? 1 : precision) + 8;
}

/// Writes x as Python's "%.<precision>g" % x at out, which has room for max_cell_chars(precision)
/// characters (no terminator); returns the end. Precision 0 means 1, as in printf; precision
/// must be in [0, kMaxCsvPrecision].
char* format_g(char* out, double x, int precision);

/// A (rows, cols) block of doubles with strides in elements (a NumPy view, any layout).
struct CsvBlock {
  const double* data = nullptr;
  std::ptrdiff_t row_stride = 0;
  std::ptrdiff_t col_stride = 0;
  std::size_t cols = 0;
};

/// The CSV lines of `rows` rows of the blocks side by side: cells joined by ',', each line ended
/// by '\n' (numpy.savetxt's bytes with fmt "%.<precision>g" and delimiter ","). Throws
/// std::invalid_argument for a precision out of range.
std::string csv_rows(const std::vector<CsvBlock>& blocks, std::size_t rows, int precision);

}  // namespace adaptarm
