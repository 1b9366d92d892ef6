// One definition of the order statistics every report uses (issue 8: five disagreeing copies
// existed): the q-quantile by linear interpolation between the order statistics of the finite
// values (the "type 7" of Hyndman & Fan, NumPy's default), so the median of an even count is
// the mean of the middle two and p95 of {1..21} is 20.
#pragma once

#include <vector>

namespace resectar::base {

// q in [0, 1]; non-finite values are ignored; 0 when no finite value is left.
double Quantile(std::vector<double> values, double q);
inline double Median(std::vector<double> values) { return Quantile(std::move(values), 0.5); }

}  // namespace resectar::base
