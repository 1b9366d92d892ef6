#include "core/calib/image_set.h"

#include <algorithm>
#include <cctype>
#include <map>

#include "core/base/error.h"

namespace resectar::calib {
namespace {

bool IsImage(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  static const char* kExt[] = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"};
  return std::find(std::begin(kExt), std::end(kExt), ext) != std::end(kExt);
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

}  // namespace

long LastNumber(const fs::path& p) {
  const std::string s = p.stem().string();
  int end = static_cast<int>(s.size()) - 1;
  while (end >= 0 && !std::isdigit(static_cast<unsigned char>(s[end]))) --end;
  if (end < 0) return -1;
  int begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(s[begin - 1]))) --begin;
  return std::stol(s.substr(begin, std::min(end - begin + 1, 15)));
}

bool NaturalLess(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])), db = std::isdigit(static_cast<unsigned char>(b[j]));
    if (da && db) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare by value: strip leading zeros, then length, then digits.
      std::size_t ia = i, jb = j;
      while (ia + 1 < ie && a[ia] == '0') ++ia;
      while (jb + 1 < je && b[jb] == '0') ++jb;
      if (ie - ia != je - jb) return ie - ia < je - jb;
      const int c = a.compare(ia, ie - ia, b, jb, je - jb);
      if (c != 0) return c < 0;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

std::vector<fs::path> ListImages(const fs::path& dir, std::vector<fs::path>* skipped) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw base::IoError(dir.string(), "not a folder");
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    if (IsImage(e.path())) {
      out.push_back(e.path());
    } else if (skipped) {
      skipped->push_back(e.path());
    }
  }
  if (ec) throw base::IoError(dir.string(), "cannot list: " + ec.message());
  std::sort(out.begin(), out.end(), [](const fs::path& a, const fs::path& b) { return NaturalLess(a.filename().string(), b.filename().string()); });
  return out;
}

std::vector<StereoPair> ListStereoPairs(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw base::IoError(dir.string(), "not a folder");
  std::vector<fs::path> left, right;
  if (fs::is_directory(dir / "left", ec) && fs::is_directory(dir / "right", ec)) {
    left = ListImages(dir / "left");
    right = ListImages(dir / "right");
  } else {
    for (const fs::path& p : ListImages(dir)) {
      const std::string name = Lower(p.filename().string());
      const bool l = name.find("left") != std::string::npos, r = name.find("right") != std::string::npos;
      if (l && !r) left.push_back(p);
      if (r && !l) right.push_back(p);
    }
    if (left.empty() && right.empty()) {
      throw base::InputError(dir.string() + ": a stereo set needs left/ and right/ folders (or image names with 'left' and 'right')");
    }
  }
  auto by_number = [](const std::vector<fs::path>& files, const char* eye) {
    std::map<long, fs::path> m;
    for (const fs::path& p : files) {
      const long n = LastNumber(p);
      if (n < 0) throw base::InputError(p.string() + ": a " + std::string(eye) + " image without a number to pair it by");
      if (m.count(n)) throw base::InputError(p.string() + " and " + m[n].string() + ": two " + eye + " images with the number " + std::to_string(n));
      m[n] = p;
    }
    return m;
  };
  const auto l = by_number(left, "left"), r = by_number(right, "right");
  std::vector<std::string> unpaired;
  for (const auto& [n, p] : l)
    if (!r.count(n)) unpaired.push_back(p.filename().string());
  for (const auto& [n, p] : r)
    if (!l.count(n)) unpaired.push_back(p.filename().string());
  if (!unpaired.empty()) {
    std::string list;
    for (std::size_t i = 0; i < unpaired.size() && i < 6; ++i) list += (i ? ", " : "") + unpaired[i];
    if (unpaired.size() > 6) list += ", …";
    throw base::InputError(dir.string() + ": " + std::to_string(left.size()) + " left and " + std::to_string(right.size()) +
                           " right images; without a partner: " + list);
  }
  if (l.empty()) throw base::InputError(dir.string() + ": no stereo pairs");
  std::vector<StereoPair> out;
  for (const auto& [n, p] : l) out.push_back({p, r.at(n), n});
  return out;
}

}  // namespace resectar::calib
