#include "core/io/image_io.h"

#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

void WriteImageAtomic(const std::filesystem::path& path, const cv::Mat& image) {
  std::vector<unsigned char> bytes;
  bool ok = false;
  try {
    ok = !image.empty() && cv::imencode(path.extension().string(), image, bytes);
  } catch (const cv::Exception& e) {
    throw base::IoError(path.string(), std::string("cannot encode the image: ") + e.what());
  }
  if (!ok) throw base::IoError(path.string(), "cannot encode the image");
  base::WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace resectar::io
