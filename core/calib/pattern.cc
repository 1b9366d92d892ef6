#include "core/calib/pattern.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <numeric>
#include <sstream>

#include <opencv2/aruco/charuco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"

namespace resectar::calib {
namespace {

using base::InputError;

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string part; std::getline(in, part, sep);) out.push_back(part);
  return out;
}

double ParsePositive(const std::string& spec, const std::string& what, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(v) || v <= 0.0) {
    throw InputError("--pattern " + spec + ": " + what + " '" + text + "' is not a positive number [mm]");
  }
  return v;
}

void ParseSize(const std::string& spec, const std::string& text, int min, int* cols, int* rows) {
  const auto x = text.find('x');
  char* e1 = nullptr;
  char* e2 = nullptr;
  const std::string a = x == std::string::npos ? "" : text.substr(0, x);
  const std::string b = x == std::string::npos ? "" : text.substr(x + 1);
  const long c = std::strtol(a.c_str(), &e1, 10);
  const long r = std::strtol(b.c_str(), &e2, 10);
  if (a.empty() || b.empty() || *e1 != '\0' || *e2 != '\0' || c < min || r < min || c > 1000 || r > 1000) {
    throw InputError("--pattern " + spec + ": '" + text + "' is not COLSxROWS with both at least " + std::to_string(min));
  }
  *cols = static_cast<int>(c);
  *rows = static_cast<int>(r);
}

const std::map<std::string, int>& Dictionaries() {
  namespace a = cv::aruco;
  static const std::map<std::string, int> names = {
      {"DICT_4X4_50", a::DICT_4X4_50},     {"DICT_4X4_100", a::DICT_4X4_100},   {"DICT_4X4_250", a::DICT_4X4_250},
      {"DICT_4X4_1000", a::DICT_4X4_1000}, {"DICT_5X5_50", a::DICT_5X5_50},     {"DICT_5X5_100", a::DICT_5X5_100},
      {"DICT_5X5_250", a::DICT_5X5_250},   {"DICT_5X5_1000", a::DICT_5X5_1000}, {"DICT_6X6_50", a::DICT_6X6_50},
      {"DICT_6X6_100", a::DICT_6X6_100},   {"DICT_6X6_250", a::DICT_6X6_250},   {"DICT_6X6_1000", a::DICT_6X6_1000},
      {"DICT_7X7_50", a::DICT_7X7_50},     {"DICT_7X7_100", a::DICT_7X7_100},   {"DICT_7X7_250", a::DICT_7X7_250},
      {"DICT_7X7_1000", a::DICT_7X7_1000}, {"DICT_ARUCO_ORIGINAL", a::DICT_ARUCO_ORIGINAL},
      {"DICT_APRILTAG_16h5", a::DICT_APRILTAG_16h5}, {"DICT_APRILTAG_25h9", a::DICT_APRILTAG_25h9},
      {"DICT_APRILTAG_36h10", a::DICT_APRILTAG_36h10}, {"DICT_APRILTAG_36h11", a::DICT_APRILTAG_36h11}};
  return names;
}

// Whether square (x, y) of a ChArUco board (y down from the top-left square) holds a marker.
// OpenCV ≥ 4.6 always leaves the top-left square black; boards made before 4.6 with an even
// number of rows start with a white (marker) square (OpenCV 4.7's setLegacyPattern documents
// the difference; 4.6 has no switch, so the legacy board is built here).
bool HasMarker(const Pattern& p, int x, int y) {
  const bool odd = (x + y) % 2 == 1;
  return (p.legacy && p.rows % 2 == 0) ? !odd : odd;
}

int MarkerCount(const Pattern& p) {
  int n = 0;
  for (int y = 0; y < p.rows; ++y)
    for (int x = 0; x < p.cols; ++x) n += HasMarker(p, x, y);
  return n;
}

cv::Ptr<cv::aruco::CharucoBoard> MakeCharucoBoard(const Pattern& p) {
  auto dict = cv::aruco::getPredefinedDictionary(Dictionaries().at(p.dictionary));
  auto board = cv::aruco::CharucoBoard::create(p.cols, p.rows, static_cast<float>(p.pitch_mm),
                                               static_cast<float>(p.marker_mm), dict);
  if (!(p.legacy && p.rows % 2 == 0)) return board;
  // The legacy layout: the markers move to the other colour of squares. The inner corners are
  // the same points; which markers neighbour each corner (the interpolation's local homography)
  // changes with them.
  const float sq = static_cast<float>(p.pitch_mm);
  const float m = static_cast<float>(p.marker_mm);
  const float d = (sq - m) / 2.0f;
  board->objPoints.clear();
  board->ids.clear();
  for (int y = 0; y < p.rows; ++y) {
    for (int x = 0; x < p.cols; ++x) {
      if (!HasMarker(p, x, y)) continue;
      const cv::Point3f c0(x * sq + d, y * sq + d, 0.0f);
      board->objPoints.push_back({c0, c0 + cv::Point3f(m, 0, 0), c0 + cv::Point3f(m, m, 0), c0 + cv::Point3f(0, m, 0)});
      board->ids.push_back(static_cast<int>(board->ids.size()));
    }
  }
  board->nearestMarkerIdx.assign(board->chessboardCorners.size(), {});
  board->nearestMarkerCorners.assign(board->chessboardCorners.size(), {});
  for (std::size_t i = 0; i < board->chessboardCorners.size(); ++i) {
    const cv::Point3f c = board->chessboardCorners[i];
    // Each inner corner touches two marker squares (diagonally opposite).
    std::vector<std::pair<float, int>> by_distance;
    for (std::size_t k = 0; k < board->objPoints.size(); ++k) {
      const auto& q = board->objPoints[k];
      const cv::Point3f centre = (q[0] + q[2]) * 0.5f;
      by_distance.push_back({static_cast<float>(cv::norm(centre - c)), static_cast<int>(k)});
    }
    std::sort(by_distance.begin(), by_distance.end());
    for (int j = 0; j < 2; ++j) {
      const int k = by_distance[j].second;
      int best = 0;
      for (int corner = 1; corner < 4; ++corner) {
        if (cv::norm(board->objPoints[k][corner] - c) < cv::norm(board->objPoints[k][best] - c)) best = corner;
      }
      board->nearestMarkerIdx[i].push_back(k);
      board->nearestMarkerCorners[i].push_back(best);
    }
  }
  return board;
}

cv::Mat Grey(const cv::Mat& image) {
  if (image.empty()) throw InputError("empty image");
  cv::Mat g;
  if (image.channels() == 1) {
    g = image;
  } else if (image.channels() == 4) {
    cv::cvtColor(image, g, cv::COLOR_BGRA2GRAY);
  } else {
    cv::cvtColor(image, g, cv::COLOR_BGR2GRAY);
  }
  if (g.depth() != CV_8U) {
    cv::Mat g8;
    double lo = 0, hi = 0;
    cv::minMaxLoc(g, &lo, &hi);
    g.convertTo(g8, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0, hi > lo ? -lo * 255.0 / (hi - lo) : 0.0);
    g = g8;
  }
  return g;
}

// Relabels a full grid detection by the 180° rotation when that makes the board's x axis point
// the preferred way (see Detect): the chessboard detector's starting corner is arbitrary, and
// the two eyes of a stereo pair must agree.
void Canonicalise(const Pattern& p, const cv::Vec2f& prefer_x, Detection* d) {
  const int n = p.num_points();
  if (static_cast<int>(d->size()) != n) return;
  const cv::Point2f x_axis = d->pixels[p.cols - 1] - d->pixels[0];
  if (x_axis.x * prefer_x[0] + x_axis.y * prefer_x[1] >= 0.0f) return;
  std::reverse(d->pixels.begin(), d->pixels.end());
}

// Refines corners found on a coarser image or by the classic detector: a window of a quarter
// of the smallest corner spacing.
void RefineCorners(const cv::Mat& grey, const Pattern& p, std::vector<cv::Point2f>* corners) {
  double spacing = 1e30;
  for (int r = 0; r < p.rows; ++r)
    for (int c = 0; c + 1 < p.cols; ++c) spacing = std::min(spacing, cv::norm((*corners)[r * p.cols + c + 1] - (*corners)[r * p.cols + c]));
  const int w = std::clamp(static_cast<int>(spacing / 4), 2, 15);
  cv::cornerSubPix(grey, *corners, cv::Size(w, w), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 0.005));
}

Detection DetectChessboard(const Pattern& p, const cv::Mat& grey, const cv::Vec2f& prefer_x) {
  Detection d;
  std::vector<cv::Point2f> corners;
  const cv::Size size(p.cols, p.rows);
  // findChessboardCornersSB misses some boards that it finds at half resolution or that the
  // classic detector finds (measured on the UCL laparoscope set: right-1095 needs the fallback),
  // so the three are tried in turn; the message says which one found it.
  const int n = p.num_points();
  bool ok = cv::findChessboardCornersSB(grey, size, corners, cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_EXHAUSTIVE | cv::CALIB_CB_ACCURACY) &&
            static_cast<int>(corners.size()) == n;
  d.message = "findChessboardCornersSB";
  if (!ok && grey.cols >= 640) {
    cv::Mat half;
    cv::resize(grey, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
    ok = cv::findChessboardCornersSB(half, size, corners, cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_EXHAUSTIVE) &&
         static_cast<int>(corners.size()) == n;
    if (ok) {
      for (auto& c : corners) c = c * 2.0f + cv::Point2f(0.5f, 0.5f);
      RefineCorners(grey, p, &corners);
      d.message = "findChessboardCornersSB at half resolution, refined";
    }
  }
  if (!ok) {
    ok = cv::findChessboardCorners(grey, size, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE) &&
         static_cast<int>(corners.size()) == n;
    if (ok) {
      RefineCorners(grey, p, &corners);
      d.message = "findChessboardCorners, refined";
    }
  }
  if (!ok) {
    d.message = "no " + std::to_string(p.cols) + "x" + std::to_string(p.rows) + " chessboard found";
    return d;
  }
  d.found = true;
  d.pixels = corners;
  d.ids.resize(corners.size());
  std::iota(d.ids.begin(), d.ids.end(), 0);
  Canonicalise(p, prefer_x, &d);
  return d;
}

Detection DetectCharuco(const Pattern& p, const cv::Mat& grey) {
  Detection d;
  const auto board = MakeCharucoBoard(p);
  std::vector<std::vector<cv::Point2f>> corners, rejected;
  std::vector<int> ids;
  auto params = cv::aruco::DetectorParameters::create();
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
  cv::aruco::detectMarkers(grey, board->dictionary, corners, ids, params, rejected);
  if (!ids.empty()) cv::aruco::refineDetectedMarkers(grey, board, corners, ids, rejected);
  // Markers whose id is not on this board (another board, or a wrong size) are dropped first.
  std::vector<std::vector<cv::Point2f>> kept;
  std::vector<int> kept_ids;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (ids[i] >= 0 && ids[i] < static_cast<int>(board->ids.size())) {
      kept.push_back(corners[i]);
      kept_ids.push_back(ids[i]);
    }
  }
  if (kept_ids.size() < 2) {
    d.message = std::to_string(kept_ids.size()) + " ArUco marker(s) of " + p.dictionary + " on the board found (need 2)";
    return d;
  }
  // The corners are interpolated here rather than by aruco::interpolateCornersCharuco: its
  // sub-pixel refinement uses a window that reaches the markers on boards of the usual
  // proportions and then settles on a marker's corner (measured on renders of a 12/9 mm board:
  // 6 px off at a quarter of the corners). Each inner corner is predicted by the homography of
  // its neighbouring detected markers (board layout: MakeCharucoBoard's nearestMarkerIdx) and
  // refined with a window that stays inside the white margin around the markers.
  std::vector<const std::vector<cv::Point2f>*> by_id(board->ids.size(), nullptr);
  for (std::size_t i = 0; i < kept_ids.size(); ++i) by_id[kept_ids[i]] = &kept[i];
  std::vector<cv::Point2f> ch;
  std::vector<int> ch_ids;
  std::vector<double> reach;  // how far each prediction may move [px]
  const double margin = (p.pitch_mm - p.marker_mm) / 2.0;
  for (std::size_t i = 0; i < board->chessboardCorners.size(); ++i) {
    std::vector<cv::Point2f> model, image;
    for (int k : board->nearestMarkerIdx[i]) {
      if (!by_id[k]) continue;
      for (int c = 0; c < 4; ++c) {
        model.push_back({board->objPoints[k][c].x, board->objPoints[k][c].y});
        image.push_back((*by_id[k])[c]);
      }
    }
    if (model.size() < 4) continue;
    const cv::Mat H = cv::findHomography(model, image, 0);
    if (H.empty()) continue;
    const cv::Point3f corner = board->chessboardCorners[i];
    std::vector<cv::Point2f> q;
    cv::perspectiveTransform(std::vector<cv::Point2f>{{corner.x, corner.y}, {corner.x + float(margin), corner.y}}, q, H);
    ch.push_back(q[0]);
    ch_ids.push_back(static_cast<int>(i));
    reach.push_back(cv::norm(q[1] - q[0]));  // the white margin's width in pixels
  }
  if (static_cast<int>(ch_ids.size()) < p.min_points()) {
    d.message = std::to_string(kept_ids.size()) + " markers but only " + std::to_string(ch_ids.size()) +
                " ChArUco corners (need " + std::to_string(p.min_points()) + ")";
    return d;
  }
  std::vector<double> sorted_reach = reach;
  std::sort(sorted_reach.begin(), sorted_reach.end());
  const int w = std::clamp(static_cast<int>(0.8 * sorted_reach[sorted_reach.size() / 2]), 2, 12);
  std::vector<cv::Point2f> refined = ch;
  cv::cornerSubPix(grey, refined, cv::Size(w, w), cv::Size(-1, -1), cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 0.005));
  {
    // A corner that ran further than the window from its prediction found something else.
    std::vector<cv::Point2f> keep_px;
    std::vector<int> keep_ids;
    for (std::size_t i = 0; i < refined.size(); ++i) {
      if (cv::norm(refined[i] - ch[i]) <= w) {
        keep_px.push_back(refined[i]);
        keep_ids.push_back(ch_ids[i]);
      }
    }
    ch = keep_px;
    ch_ids = keep_ids;
  }
  if (static_cast<int>(ch_ids.size()) < p.min_points()) {
    d.message = std::to_string(kept_ids.size()) + " markers but only " + std::to_string(ch_ids.size()) +
                " ChArUco corners refined (need " + std::to_string(p.min_points()) + ")";
    return d;
  }
  std::vector<int> order(ch_ids.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return ch_ids[a] < ch_ids[b]; });
  for (int i : order) {
    d.ids.push_back(ch_ids[i]);
    d.pixels.push_back(ch[i]);
  }
  d.found = true;
  d.message = std::to_string(kept_ids.size()) + " markers, " + std::to_string(ch_ids.size()) + " corners";
  return d;
}

// --- The UCL dot grid --------------------------------------------------------------------------
// Hand-written because OpenCV's findCirclesGrid needs the whole grid in view and knows nothing
// of the fiducials. The four large dots sit on grid positions placed symmetrically about the
// grid's centre: columns c0 = (cols−1)/3 and cols−1−c0, rows
// r0 = round((rows−1)·5/17) and rows−1−r0 — for the 25×18 board, (8, 5), (16, 5), (16, 12),
// (8, 12). Their rectangle is 8 × 7 pitches, which settles the 90° ambiguity; the 180° one is
// settled by the caller's preferred direction of the board's x axis.
struct Fiducials {
  int c0, c1, r0, r1;
};
Fiducials DotFiducials(const Pattern& p) {
  const int c0 = static_cast<int>(std::lround((p.cols - 1) / 3.0));
  const int r0 = static_cast<int>(std::lround((p.rows - 1) * 5.0 / 17.0));
  return {c0, p.cols - 1 - c0, r0, p.rows - 1 - r0};
}

Detection DetectDots(const Pattern& p, const cv::Mat& grey, const cv::Vec2f& prefer_x) {
  Detection d;
  cv::SimpleBlobDetector::Params bp;
  bp.blobColor = 0;
  bp.minThreshold = 20;
  bp.maxThreshold = 220;
  bp.thresholdStep = 10;
  bp.filterByArea = true;
  bp.minArea = 12;
  bp.maxArea = static_cast<float>(0.02 * grey.total());
  bp.filterByCircularity = true;
  bp.minCircularity = 0.6f;
  bp.filterByConvexity = true;
  bp.minConvexity = 0.85f;
  bp.filterByInertia = true;
  bp.minInertiaRatio = 0.15f;
  bp.minDistBetweenBlobs = 3;
  // The board's white divided out first (its closing by a disc wider than the fiducials, at half
  // resolution): a vignetted or shadowed part of the board then has the contrast of the rest.
  cv::Mat small, background, flat;
  cv::resize(grey, small, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  const int k = std::max(15, (std::max(small.cols, small.rows) / 15) | 1);
  cv::morphologyEx(small, background, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k)));
  cv::GaussianBlur(background, background, cv::Size(), k / 4.0);
  cv::resize(background, background, grey.size(), 0, 0, cv::INTER_LINEAR);
  background.convertTo(background, CV_32F);
  grey.convertTo(flat, CV_32F);
  flat = 220.0f * flat / cv::max(background, 12.0f);
  flat.convertTo(flat, CV_8U);
  std::vector<cv::KeyPoint> blobs;
  cv::SimpleBlobDetector::create(bp)->detect(flat, blobs);
  if (blobs.size() < 8) {
    d.message = "only " + std::to_string(blobs.size()) + " dots found";
    return d;
  }
  std::vector<float> sizes;
  for (const auto& b : blobs) sizes.push_back(b.size);
  std::nth_element(sizes.begin(), sizes.begin() + sizes.size() / 2, sizes.end());
  const float median = sizes[sizes.size() / 2];
  // Fiducial candidates: dots well above the median size (a dark corner of the image can pass
  // the blob filters too, so every 4 of the 7 largest candidates are tried).
  std::vector<int> big;
  for (int i = 0; i < static_cast<int>(blobs.size()); ++i) {
    if (blobs[i].size > 1.8f * median && blobs[i].size < 6.0f * median) big.push_back(i);
  }
  std::sort(big.begin(), big.end(), [&](int a, int b) { return blobs[a].size > blobs[b].size; });
  if (big.size() < 4) {
    d.message = std::to_string(blobs.size()) + " dots but " + std::to_string(big.size()) + " of the 4 fiducial dots";
    return d;
  }
  if (big.size() > 7) big.resize(7);
  const Fiducials f = DotFiducials(p);
  const std::vector<cv::Point2f> model = {{float(f.c0), float(f.r0)}, {float(f.c1), float(f.r0)},
                                          {float(f.c1), float(f.r1)}, {float(f.c0), float(f.r1)}};
  // Exact nearest dot by a linear scan: a few hundred dots, and an approximate k-d tree search
  // returned a farther dot at the grid's edge.
  auto nearest = [&](const cv::Point2d& q, float* dist2) {
    int best = -1;
    double bd = 1e300;
    for (int i = 0; i < static_cast<int>(blobs.size()); ++i) {
      const double dx = blobs[i].pt.x - q.x, dy = blobs[i].pt.y - q.y, dd = dx * dx + dy * dy;
      if (dd < bd) {
        bd = dd;
        best = i;
      }
    }
    *dist2 = static_cast<float>(bd);
    return best;
  };
  // Assigns each grid position the nearest blob within `gate` of the local pitch (one blob
  // to one position, the closer claim wins).
  auto assign = [&](const std::function<cv::Point2d(double, double)>& map, double gate, std::vector<int>* blob_of) {
    blob_of->assign(p.num_points(), -1);
    std::vector<float> claim(blobs.size(), 1e30f);
    std::vector<int> owner(blobs.size(), -1);
    for (int r = 0; r < p.rows; ++r) {
      for (int c = 0; c < p.cols; ++c) {
        const cv::Point2d q = map(c, r);
        const double pitch = std::min(cv::norm(map(c + 1, r) - q), cv::norm(map(c, r + 1) - q));
        if (!std::isfinite(q.x) || !std::isfinite(q.y) || !(pitch > 1.0)) continue;
        float d2 = 0;
        const int b = nearest(q, &d2);
        if (b < 0 || std::sqrt(d2) > gate * pitch || d2 >= claim[b]) continue;
        if (owner[b] >= 0) (*blob_of)[owner[b]] = -1;
        claim[b] = d2;
        owner[b] = r * p.cols + c;
        (*blob_of)[r * p.cols + c] = b;
      }
    }
    return static_cast<int>(std::count_if(blob_of->begin(), blob_of->end(), [](int b) { return b >= 0; }));
  };
  auto apply = [](const cv::Mat& h, double c, double r) {
    const double w = h.at<double>(2, 0) * c + h.at<double>(2, 1) * r + h.at<double>(2, 2);
    return cv::Point2d((h.at<double>(0, 0) * c + h.at<double>(0, 1) * r + h.at<double>(0, 2)) / w,
                       (h.at<double>(1, 0) * c + h.at<double>(1, 1) * r + h.at<double>(1, 2)) / w);
  };
  // For each 4 candidates, clockwise on screen (y down) against the model's clockwise from
  // (c0, r0): the four rotations of the assignment (a reflection cannot be seen from the
  // front), scored by the dots the homography predicts.
  struct Candidate {
    int matched = -1;
    cv::Mat H;
  };
  std::vector<Candidate> best(4);  // per rotation, of the best quadruple
  int best_total = -1, alternative = 0;
  const int nb = static_cast<int>(big.size());
  for (int i0 = 0; i0 < nb; ++i0)
    for (int i1 = i0 + 1; i1 < nb; ++i1)
      for (int i2 = i1 + 1; i2 < nb; ++i2)
        for (int i3 = i2 + 1; i3 < nb; ++i3) {
          std::vector<int> quad = {big[i0], big[i1], big[i2], big[i3]};
          cv::Point2f centre(0, 0);
          for (int i : quad) centre += blobs[i].pt * 0.25f;
          std::sort(quad.begin(), quad.end(), [&](int a, int b) {
            return std::atan2(blobs[a].pt.y - centre.y, blobs[a].pt.x - centre.x) <
                   std::atan2(blobs[b].pt.y - centre.y, blobs[b].pt.x - centre.x);
          });
          std::vector<Candidate> rot(4);
          for (int shift = 0; shift < 4; ++shift) {
            std::vector<cv::Point2f> img(4);
            for (int k = 0; k < 4; ++k) img[k] = blobs[quad[(k + shift) % 4]].pt;
            rot[shift].H = cv::getPerspectiveTransform(model, img);
            std::vector<int> blob_of;
            rot[shift].matched = assign([&](double c, double r) { return apply(rot[shift].H, c, r); }, 0.3, &blob_of);
          }
          const int top = std::max({rot[0].matched, rot[1].matched, rot[2].matched, rot[3].matched});
          if (top > best_total) {
            best_total = top;
            best = rot;
            std::vector<int> m = {rot[0].matched, rot[1].matched, rot[2].matched, rot[3].matched};
            std::sort(m.rbegin(), m.rend());
            alternative = m[2];
          }
        }
  int shift = 0;
  for (int k = 1; k < 4; ++k)
    if (best[k].matched > best[shift].matched) shift = k;
  // The best and its 180° twin score alike (the board is symmetric); keep the one whose x axis
  // points the preferred way.
  {
    const double rm = (f.r0 + f.r1) / 2.0;
    const cv::Point2d a = apply(best[shift].H, f.c1, rm) - apply(best[shift].H, f.c0, rm);
    if (a.x * prefer_x[0] + a.y * prefer_x[1] < 0.0) shift = (shift + 2) % 4;
  }
  const cv::Mat h = best[shift].H;
  auto homography = [&](double c, double r) { return apply(h, c, r); };
  std::vector<int> blob_of;
  assign(homography, 0.3, &blob_of);
  std::vector<char> used(blobs.size(), 0);
  for (int id = 0; id < p.num_points(); ++id) {
    const int c = id % p.cols, r = id / p.cols;
    if (blob_of[id] >= 0 && (c < f.c0 - 1 || c > f.c1 + 1 || r < f.r0 - 1 || r > f.r1 + 1)) blob_of[id] = -1;
    if (blob_of[id] >= 0) used[blob_of[id]] = 1;
  }
  // Grow outwards from what is identified: each unidentified grid position is predicted by an
  // affine map fitted to the identified ones in its 5×5 grid neighbourhood (local, so the lens
  // distortion does not matter) and takes the nearest free dot within 0.3 of the local pitch.
  for (bool grew = true; grew;) {
    grew = false;
    for (int id = 0; id < p.num_points(); ++id) {
      if (blob_of[id] >= 0) continue;
      const int c = id % p.cols, r = id / p.cols;
      std::vector<cv::Point2f> g, px;
      for (int dr = -2; dr <= 2; ++dr)
        for (int dc = -2; dc <= 2; ++dc) {
          const int cc = c + dc, rr = r + dr;
          if (cc < 0 || rr < 0 || cc >= p.cols || rr >= p.rows) continue;
          const int b = blob_of[rr * p.cols + cc];
          if (b < 0) continue;
          g.push_back(cv::Point2f(float(dc), float(dr)));  // centred on the position predicted
          px.push_back(blobs[b].pt);
        }
      if (g.size() < 4) continue;
      // Least-squares affine grid → pixels (needs the neighbours off one line).
      cv::Mat A(static_cast<int>(g.size()), 3, CV_64F), B(static_cast<int>(g.size()), 2, CV_64F);
      for (int i = 0; i < A.rows; ++i) {
        A.at<double>(i, 0) = g[i].x;
        A.at<double>(i, 1) = g[i].y;
        A.at<double>(i, 2) = 1.0;
        B.at<double>(i, 0) = px[i].x;
        B.at<double>(i, 1) = px[i].y;
      }
      cv::Mat X;
      if (!cv::solve(A, B, X, cv::DECOMP_SVD)) continue;
      cv::Mat w;
      cv::SVD::compute(A, w);
      if (w.at<double>(2) < 0.05 * w.at<double>(0)) continue;  // neighbours on one line
      const cv::Point2d q(X.at<double>(2, 0), X.at<double>(2, 1));
      const double pitch = std::min(std::hypot(X.at<double>(0, 0), X.at<double>(0, 1)), std::hypot(X.at<double>(1, 0), X.at<double>(1, 1)));
      float d2 = 0;
      const int b = nearest(q, &d2);
      if (b < 0 || used[b] || std::sqrt(d2) > 0.3 * pitch) continue;
      blob_of[id] = b;
      used[b] = 1;
      grew = true;
    }
  }
  const int matched = static_cast<int>(std::count_if(blob_of.begin(), blob_of.end(), [](int b) { return b >= 0; }));
  if (matched < p.min_points()) {
    d.message = std::to_string(matched) + " grid dots identified (need " + std::to_string(p.min_points()) + "; " +
                std::to_string(blobs.size()) + " dots, the fiducials' homography matched " + std::to_string(best_total) + ")";
    return d;
  }
  for (int id = 0; id < p.num_points(); ++id) {
    if (blob_of[id] < 0) continue;
    d.ids.push_back(id);
    d.pixels.push_back(blobs[blob_of[id]].pt);
  }
  d.found = true;
  d.message = std::to_string(matched) + " dots; fiducial rotation score " + std::to_string(best_total) + " vs " +
              std::to_string(alternative) + " for the 90° alternatives; the 180° flip settled by the preferred x direction (" +
              std::to_string(prefer_x[0]) + ", " + std::to_string(prefer_x[1]) + ")";
  return d;
}

}  // namespace

Pattern Pattern::Parse(const std::string& spec) {
  const auto parts = Split(spec, ':');
  Pattern p;
  if (parts.empty()) throw InputError("--pattern: empty; give chessboard:COLSxROWS:SQUARE_MM, charuco:… or dots:…");
  const std::string& kind = parts[0];
  if (kind == "chessboard") {
    if (parts.size() != 3) throw InputError("--pattern " + spec + ": expected chessboard:COLSxROWS:SQUARE_MM (inner corners)");
    p.kind = PatternKind::kChessboard;
    ParseSize(spec, parts[1], 2, &p.cols, &p.rows);
    p.pitch_mm = ParsePositive(spec, "square size", parts[2]);
  } else if (kind == "charuco") {
    if (parts.size() != 5 && parts.size() != 6) {
      throw InputError("--pattern " + spec + ": expected charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT[:legacy] (squares)");
    }
    p.kind = PatternKind::kCharuco;
    ParseSize(spec, parts[1], 3, &p.cols, &p.rows);
    p.pitch_mm = ParsePositive(spec, "square size", parts[2]);
    p.marker_mm = ParsePositive(spec, "marker size", parts[3]);
    if (p.marker_mm >= p.pitch_mm) throw InputError("--pattern " + spec + ": the marker must be smaller than the square");
    p.dictionary = parts[4];
    if (!Dictionaries().count(p.dictionary)) {
      throw InputError("--pattern " + spec + ": unknown ArUco dictionary '" + p.dictionary + "' (e.g. DICT_5X5_100, DICT_4X4_50)");
    }
    if (parts.size() == 6) {
      if (parts[5] != "legacy") throw InputError("--pattern " + spec + ": the sixth part can only be 'legacy'");
      p.legacy = true;
    }
    const int needed = MarkerCount(p);
    const auto dict = cv::aruco::getPredefinedDictionary(Dictionaries().at(p.dictionary));
    if (dict->bytesList.rows < needed) {
      throw InputError("--pattern " + spec + ": the board needs " + std::to_string(needed) + " markers but " + p.dictionary +
                       " has " + std::to_string(dict->bytesList.rows));
    }
  } else if (kind == "dots") {
    if (parts.size() != 3) throw InputError("--pattern " + spec + ": expected dots:COLSxROWS:PITCH_MM");
    p.kind = PatternKind::kDots;
    ParseSize(spec, parts[1], 7, &p.cols, &p.rows);
    p.pitch_mm = ParsePositive(spec, "dot pitch", parts[2]);
  } else {
    throw InputError("--pattern " + spec + ": unknown pattern '" + kind + "' (chessboard, charuco or dots)");
  }
  return p;
}

std::string Pattern::ToString() const {
  std::ostringstream s;
  s << (kind == PatternKind::kChessboard ? "chessboard" : kind == PatternKind::kCharuco ? "charuco" : "dots") << ":" << cols << "x"
    << rows << ":" << pitch_mm;
  if (kind == PatternKind::kCharuco) s << ":" << marker_mm << ":" << dictionary << (legacy ? ":legacy" : "");
  return s.str();
}

int Pattern::num_points() const {
  return kind == PatternKind::kCharuco ? (cols - 1) * (rows - 1) : cols * rows;
}

cv::Point3f Pattern::ObjectPoint(int id) const {
  const int per_row = kind == PatternKind::kCharuco ? cols - 1 : cols;
  const int c = id % per_row, r = id / per_row;
  const double off = kind == PatternKind::kCharuco ? 1.0 : 0.0;
  return {static_cast<float>((c + off) * pitch_mm), static_cast<float>((r + off) * pitch_mm), 0.0f};
}

int Pattern::min_points() const {
  switch (kind) {
    case PatternKind::kChessboard: return num_points();
    case PatternKind::kCharuco: return std::min(6, num_points());
    case PatternKind::kDots: return std::min(20, num_points());
  }
  return num_points();
}

Detection Detect(const Pattern& pattern, const cv::Mat& image, const cv::Vec2f& prefer_x) {
  const cv::Mat grey = Grey(image);
  switch (pattern.kind) {
    case PatternKind::kChessboard: return DetectChessboard(pattern, grey, prefer_x);
    case PatternKind::kCharuco: return DetectCharuco(pattern, grey);
    case PatternKind::kDots: return DetectDots(pattern, grey, prefer_x);
  }
  return {};
}

cv::Vec2f BoardXDirection(const Pattern& pattern, const Detection& d) {
  if (d.size() < 2) return {1.0f, 0.0f};
  // The pixel direction between the detected points farthest apart in board x.
  std::size_t lo = 0, hi = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    if (pattern.ObjectPoint(d.ids[i]).x < pattern.ObjectPoint(d.ids[lo]).x) lo = i;
    if (pattern.ObjectPoint(d.ids[i]).x > pattern.ObjectPoint(d.ids[hi]).x) hi = i;
  }
  const cv::Point2f v = d.pixels[hi] - d.pixels[lo];
  const float n = std::hypot(v.x, v.y);
  return n > 0 ? cv::Vec2f(v.x / n, v.y / n) : cv::Vec2f(1.0f, 0.0f);
}

cv::Point2d PrintOffsetMm(const Pattern& p) {
  switch (p.kind) {
    case PatternKind::kChessboard: return {2.0 * p.pitch_mm, 2.0 * p.pitch_mm};  // margin + one square
    case PatternKind::kCharuco: return {p.pitch_mm, p.pitch_mm};
    case PatternKind::kDots: return {p.pitch_mm, p.pitch_mm};
  }
  return {};
}

cv::Mat DrawPattern(const Pattern& p, double px_per_mm) {
  const double margin = p.pitch_mm;
  double w_mm = 0, h_mm = 0;
  if (p.kind == PatternKind::kChessboard) {
    w_mm = (p.cols + 1) * p.pitch_mm + 2 * margin;
    h_mm = (p.rows + 1) * p.pitch_mm + 2 * margin;
  } else if (p.kind == PatternKind::kCharuco) {
    w_mm = p.cols * p.pitch_mm + 2 * margin;
    h_mm = p.rows * p.pitch_mm + 2 * margin;
  } else {
    w_mm = (p.cols - 1) * p.pitch_mm + 2 * margin;
    h_mm = (p.rows - 1) * p.pitch_mm + 2 * margin;
  }
  cv::Mat img(static_cast<int>(std::lround(h_mm * px_per_mm)), static_cast<int>(std::lround(w_mm * px_per_mm)), CV_8UC1,
              cv::Scalar(255));
  auto px = [&](double mm) { return static_cast<int>(std::lround(mm * px_per_mm)); };
  if (p.kind == PatternKind::kChessboard) {
    for (int y = 0; y <= p.rows; ++y)
      for (int x = 0; x <= p.cols; ++x)
        if ((x + y) % 2 == 0) {
          cv::rectangle(img, cv::Point(px(margin + x * p.pitch_mm), px(margin + y * p.pitch_mm)),
                        cv::Point(px(margin + (x + 1) * p.pitch_mm) - 1, px(margin + (y + 1) * p.pitch_mm) - 1), cv::Scalar(0),
                        cv::FILLED);
        }
  } else if (p.kind == PatternKind::kCharuco) {
    const auto dict = cv::aruco::getPredefinedDictionary(Dictionaries().at(p.dictionary));
    int id = 0;
    const int side = px(p.marker_mm);
    for (int y = 0; y < p.rows; ++y)
      for (int x = 0; x < p.cols; ++x) {
        const cv::Point tl(px(margin + x * p.pitch_mm), px(margin + y * p.pitch_mm));
        if (!HasMarker(p, x, y)) {
          cv::rectangle(img, tl, cv::Point(px(margin + (x + 1) * p.pitch_mm) - 1, px(margin + (y + 1) * p.pitch_mm) - 1),
                        cv::Scalar(0), cv::FILLED);
          continue;
        }
        cv::Mat marker;
        cv::aruco::drawMarker(dict, id++, side, marker, 1);
        const int ox = px(margin + x * p.pitch_mm + (p.pitch_mm - p.marker_mm) / 2);
        const int oy = px(margin + y * p.pitch_mm + (p.pitch_mm - p.marker_mm) / 2);
        marker.copyTo(img(cv::Rect(ox, oy, side, side)));
      }
  } else {
    const Fiducials f = DotFiducials(p);
    for (int r = 0; r < p.rows; ++r)
      for (int c = 0; c < p.cols; ++c) {
        const bool fid = (c == f.c0 || c == f.c1) && (r == f.r0 || r == f.r1);
        const double radius = (fid ? 0.6 : 0.2) * p.pitch_mm;
        // Sub-pixel centres, drawn with 4 fractional bits; pixel i spans [i, i + 1) / px_per_mm,
        // so a point at x mm lies at index x · px_per_mm − 0.5.
        auto sub = [&](double mm) { return static_cast<int>(std::lround(16.0 * (mm * px_per_mm - 0.5))); };
        cv::circle(img, cv::Point(sub(margin + c * p.pitch_mm), sub(margin + r * p.pitch_mm)),
                   static_cast<int>(std::lround(16.0 * radius * px_per_mm)), cv::Scalar(0), cv::FILLED, cv::LINE_AA, 4);
      }
  }
  return img;
}

std::vector<cv::Point3f> ObjectPoints(const Pattern& pattern, const Detection& d) {
  std::vector<cv::Point3f> out;
  out.reserve(d.size());
  for (int id : d.ids) out.push_back(pattern.ObjectPoint(id));
  return out;
}

}  // namespace resectar::calib
