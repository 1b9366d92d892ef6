// Calibration patterns and their detection (issue 18; seed 002 §4.1 calibrates with Zhang's
// method on a planar pattern):
//   chessboard:COLSxROWS:SQUARE_MM                  COLS×ROWS inner corners
//   charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT[:legacy]  COLS×ROWS squares, DICT an OpenCV name
//                                                   (DICT_5X5_100); `legacy`: the layout of boards
//                                                   printed with OpenCV < 4.6 (marker 0 in the
//                                                   top-left square when ROWS is even)
//   dots:COLSxROWS:PITCH_MM                         the UCL dot grid (COLS×ROWS small dots and 4
//                                                   large fiducial dots), see DetectDots
// Board frame: x along the columns, y along the rows (down the printed board), z = 0 on the
// board, millimetres; a point's id is its row-major index (row · COLS + col for chessboards and
// dot grids, OpenCV's ChArUco corner ids — (COLS−1)·row + col over the inner corners — for
// ChArUco).
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace resectar::calib {

enum class PatternKind { kChessboard, kCharuco, kDots };

struct Pattern {
  PatternKind kind = PatternKind::kChessboard;
  int cols = 0;             // chessboard / dots: inner corners or dots per row; ChArUco: squares
  int rows = 0;
  double pitch_mm = 0.0;    // square side or dot pitch [mm]
  double marker_mm = 0.0;   // ChArUco marker side [mm]
  std::string dictionary;   // ChArUco: "DICT_5X5_100"
  bool legacy = false;      // ChArUco: the pre-4.6 layout

  // Parses the forms above; throws base::InputError naming the part that is wrong.
  static Pattern Parse(const std::string& spec);
  std::string ToString() const;
  // Number of point ids (corners or dots) of the whole pattern.
  int num_points() const;
  // The board-frame position [mm] of point `id`.
  cv::Point3f ObjectPoint(int id) const;
  // A point set needs this many points to constrain a view (≥ 4 non-collinear for a homography;
  // more for a partly seen ChArUco board to be worth keeping).
  int min_points() const;
};

// One view's detected points: ids into the pattern and their pixel positions (OpenCV's pixel
// convention, sub-pixel refined).
struct Detection {
  bool found = false;
  std::vector<int> ids;
  std::vector<cv::Point2f> pixels;
  std::string message;  // why nothing was found, or how the orientation was settled (dots)
  std::size_t size() const { return ids.size(); }
};

// Detects the pattern in a grey, BGR or BGRA image. Chessboards: findChessboardCornersSB;
// ChArUco: aruco marker detection + OpenCV's corner interpolation; dots: blob detection, the 4
// fiducials' homography and a cubic grid map grown outwards (pattern.cc says why by hand).
// Chessboards and dot grids look the same after a 180° turn; the labelling chosen is the one
// whose board x axis points along `prefer_x` in the image (a unit pixel direction): the default
// is "to the right", BoardXDirection of the left eye's detection for the right eye, or of the
// previous view for a sequence. Detection::message says what settled it.
Detection Detect(const Pattern& pattern, const cv::Mat& image, const cv::Vec2f& prefer_x = {1.0f, 0.0f});
// The unit pixel direction of the board's x axis in a detection.
cv::Vec2f BoardXDirection(const Pattern& pattern, const Detection& d);

// Renders the pattern as printed, for tests and the phantom's calibration captures: `px_per_mm`
// pixels per millimetre with a white margin of one pitch. The board frame's origin is at pixel
// ((margin + offset) · px_per_mm) where offset is PrintOffsetMm().
cv::Mat DrawPattern(const Pattern& pattern, double px_per_mm);
// Where the board frame's origin lies on the printed image [mm from its top-left corner].
cv::Point2d PrintOffsetMm(const Pattern& pattern);

// The object points of a detection, in its order.
std::vector<cv::Point3f> ObjectPoints(const Pattern& pattern, const Detection& d);

}  // namespace resectar::calib
