// Images written whole or not at all: encoded by the file's extension (.png, .tiff, .jpg; 32-bit
// float for .tiff) and moved into place through a temporary file, so a failure leaves neither a
// half file nor a changed old one.
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

namespace resectar::io {

// Throws base::IoError naming the file when the image cannot be encoded or written.
void WriteImageAtomic(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace resectar::io
