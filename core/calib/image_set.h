// The image sets a calibration reads (issue 18): a folder's images in natural name order
// ("img2" before "img10"), files that are not images skipped; stereo sets as DIR/left/ and
// DIR/right/ (or, failing those, one folder whose names say "left" and "right"), paired by the
// last number in their names.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace resectar::calib {

namespace fs = std::filesystem;

// The last run of digits in the file's stem ("calib.left.images.12" → 12), −1 when none.
long LastNumber(const fs::path& p);

// a < b in natural order: runs of digits compare as numbers.
bool NaturalLess(const std::string& a, const std::string& b);

// The image files (png, jpg, jpeg, bmp, tif, tiff, ppm, pgm; any case) directly in `dir`, in
// natural order. Throws base::IoError when `dir` is not a folder. `skipped` gets the other files.
std::vector<fs::path> ListImages(const fs::path& dir, std::vector<fs::path>* skipped = nullptr);

struct StereoPair {
  fs::path left, right;
  long number = -1;  // the number both names end with
};
// The stereo pairs of `dir`. Throws base::InputError naming the files when a number is missing
// from a name, appears twice in one eye, or has no partner in the other eye, and when no pair
// is found.
std::vector<StereoPair> ListStereoPairs(const fs::path& dir);

}  // namespace resectar::calib
