// The Annotate step's drawing tools (issue 15; core paper §2.3: rough finger strokes snapped by
// intelligent scissors, "typically taking less than 10 seconds for a single keyframe", four or
// more model ↔ image correspondences, a rough lasso to crop the cloud).
//
// AnnotationCanvas shows one undistorted keyframe, letterboxed, zoomable (wheel, pinch) and
// pannable (middle or right drag, two fingers). Its tools:
//   Stroke — drawn freehand (mouse or one finger); on release it is snapped to the image's edges
//            by the same reg::SnapStroke `register` uses, within the band set beside the canvas;
//   Lasso  — a closed polygon; one that crosses itself is flagged (red, dashed) and not saved;
//   Pair   — a click places a correspondence's image point; the matching point is then picked
//            on the model in the 3D view beside it (AnnotateEditor); pairs are numbered in both;
//   Shaft  — a drag draws one straight edge of a tool shaft; two edges on one keyframe make one
//            shaft view of the port chosen beside the canvas (issue 15's ports from shafts);
//   Erase  — a click removes the nearest stroke, lasso, pair or shaft within 12 px.
// Ctrl+Z / Ctrl+Shift+Z undo and redo every change (a bad snap is one Ctrl+Z), Esc drops what
// is being drawn. Coordinates are the annotations': pixels of the undistorted keyframe in the
// OpenCV convention ((0, 0) = the centre of the top-left pixel).
//
// AnnotateEditor is the step's "Draw" view: the keyframe list (which ones carry annotations),
// the tools, the canvas, the 3D model for picking, the pairs with their live PnP residuals once
// there are four, the cloud the lasso keeps (a second 3D tab, recomputed with recon::CropCloud
// as the lasso changes), and Save — which writes the annotations through `annotate`'s own
// import (pipeline::RunAnnotate: validated, then copied), the validation error shown beside the
// item it names (the keyframe in the list, the pairs' table or the lasso). Shafts are saved to
// annotations/shafts.json and "Estimate ports" runs `ports --shafts` on them. The time spent
// drawing strokes on each keyframe is measured.
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <array>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <QImage>
#include <QWidget>
#include <opencv2/core.hpp>

#include "core/io/annotations.h"

class QLabel;
class QListWidget;
class QTableWidget;
class QDoubleSpinBox;
class QButtonGroup;
class QComboBox;
class QTabWidget;

namespace resectar::io {
struct PointCloud;
}

namespace resectar::ui {

namespace fs = std::filesystem;
class View3D;

// Everything the operator has drawn (all keyframes).
struct AnnotationDoc {
  struct Stroke {
    io::Polyline2d rough, snapped;
  };
  std::map<int, std::vector<Stroke>> strokes;  // per keyframe
  int init_frame = -1;                         // the keyframe of the pairs
  std::vector<io::InitPair> pairs;             // complete pairs
  std::optional<Eigen::Vector2d> pending;      // a pair's image point waiting for its model point
  std::map<int, io::Polyline2d> lassos;        // per keyframe
  // A tool shaft seen in one keyframe: its edges (each two points), complete with two.
  struct Shaft {
    std::string port;
    int frame = -1;
    std::vector<std::array<Eigen::Vector2d, 2>> edges;
  };
  std::vector<Shaft> shafts;
  bool operator==(const AnnotationDoc& o) const;
};

class AnnotationCanvas : public QWidget {
 public:
  enum class Tool { kStroke, kLasso, kPair, kShaft, kErase };
  explicit AnnotationCanvas(QWidget* parent = nullptr);

  // The keyframe shown: its frame, the undistorted image (BGR, for the snapping).
  void SetKeyframe(int frame, const cv::Mat& bgr);
  int frame() const { return frame_; }
  void SetTool(Tool tool) { tool_ = tool; }
  Tool tool() const { return tool_; }
  void SetBand(double px) { band_px_ = px; }
  double band() const { return band_px_; }
  // The port the Shaft tool marks shafts of.
  void SetShaftPort(const std::string& port) { shaft_port_ = port; }

  AnnotationDoc& doc() { return doc_; }
  const AnnotationDoc& doc() const { return doc_; }
  void SetDoc(AnnotationDoc doc);  // clears the history
  // Records the document before a change (for undo); every editing path calls it.
  void Checkpoint();
  void Undo();
  void Redo();
  bool CanUndo() const { return !undo_.empty(); }
  bool CanRedo() const { return !redo_.empty(); }

  // The view: `zoom` × the letterbox fit, `centre` the image point at the widget's centre.
  void SetView(double zoom, const Eigen::Vector2d& centre);
  double zoom() const { return zoom_; }
  Eigen::Vector2d centre() const { return centre_; }
  double Scale() const;  // widget px per image px
  QPointF WidgetFromImage(const Eigen::Vector2d& p) const;
  Eigen::Vector2d ImageFromWidget(const QPointF& w) const;

  // Whether a lasso crosses itself (drawn flagged, not saved).
  static bool LassoIsBad(const io::Polyline2d& lasso);
  // Seconds spent drawing strokes on each keyframe (first press to last release).
  const std::map<int, double>& stroke_seconds() const { return stroke_seconds_; }

  std::function<void()> on_changed;                          // the document changed
  std::function<void(const Eigen::Vector2d&)> on_pair_pixel;  // a pair's image point was placed

 protected:
  void paintEvent(QPaintEvent* event) override;
  void mousePressEvent(QMouseEvent* event) override;
  void mouseMoveEvent(QMouseEvent* event) override;
  void mouseReleaseEvent(QMouseEvent* event) override;
  void wheelEvent(QWheelEvent* event) override;
  void keyPressEvent(QKeyEvent* event) override;
  bool event(QEvent* event) override;  // touch

 private:
  void Begin(const QPointF& w);
  void Extend(const QPointF& w);
  void Finish();
  void Cancel();
  void Changed();
  void EraseAt(const Eigen::Vector2d& p);

  int frame_ = -1;
  cv::Mat bgr_;
  QImage image_;
  Tool tool_ = Tool::kStroke;
  double band_px_ = 8.0;
  std::string shaft_port_ = "left";
  AnnotationDoc doc_;
  std::vector<AnnotationDoc> undo_, redo_;
  io::Polyline2d drawing_;
  bool is_drawing_ = false;
  double zoom_ = 1.0;
  Eigen::Vector2d centre_ = Eigen::Vector2d::Zero();
  QPointF pan_from_;
  bool panning_ = false;
  // Two-finger pinch: the fingers' distance and the zoom at its start, and the image point
  // that was under their midpoint.
  double pinch_distance_ = 0.0, pinch_zoom_ = 1.0;
  Eigen::Vector2d pinch_centre_ = Eigen::Vector2d::Zero();
  bool pinching_ = false;
  std::map<int, double> stroke_seconds_;
  std::chrono::steady_clock::time_point stroke_start_;
};

class AnnotateEditor : public QWidget {
 public:
  explicit AnnotateEditor(QWidget* parent = nullptr);
  // Loads the case's keyframes and its existing annotations (if they read).
  void Load(const fs::path& case_dir);
  // Saves through annotate's import; returns "" or the validation error (also shown).
  std::string Save();

  AnnotationCanvas* canvas() const { return canvas_; }
  View3D* model_view() const { return model_; }
  QListWidget* keyframes() const { return list_; }
  // The PnP reprojection residual of each pair [px] once there are four or more (else empty).
  const std::vector<double>& residuals() const { return residuals_; }
  // Shows keyframe `frame` (false when it is not a keyframe).
  bool ShowKeyframe(int frame);
  // Completes the pending pair with a model point (what a pick in the 3D view does).
  void PickModelPoint(const Eigen::Vector3d& model_mm);
  // The points the lasso(s) keep of the dense cloud (what the "Cropped cloud" tab shows), or -1
  // without a dense cloud or a lasso that can be applied.
  int cropped_points() const { return cropped_points_; }
  // Saves the shafts (annotations/shafts.json) and estimates the ports from them (`ports
  // --shafts --force`, in the reference keyframe's frame); returns "" or the error (also shown).
  std::string EstimatePorts();
  // The text beside an item after a failed save ("" when none): "pairs", "lasso", or a keyframe.
  QString ItemError(const std::string& item) const;

 private:
  void Refresh();
  void UpdatePairs();
  void UpdateCropPreview();
  void ShowItemErrors(const std::string& message);
  void SaveShafts();

  fs::path case_dir_;
  std::map<int, fs::path> images_;  // keyframe -> image
  Eigen::Matrix3d K_ = Eigen::Matrix3d::Identity();
  AnnotationCanvas* canvas_ = nullptr;
  View3D* model_ = nullptr;
  QListWidget* list_ = nullptr;
  QTableWidget* pairs_ = nullptr;
  QDoubleSpinBox* band_ = nullptr;
  QLabel* status_ = nullptr;
  QLabel* pairs_error_ = nullptr;
  QComboBox* shaft_port_ = nullptr;
  QTabWidget* right_ = nullptr;
  View3D* cloud_view_ = nullptr;
  std::vector<double> residuals_;
  int cropped_points_ = -1;
  bool preview_valid_ = false;
  std::map<int, io::Polyline2d> previewed_lassos_;
  std::shared_ptr<const io::PointCloud> dense_;  // read once per case, on the first preview
  std::map<std::string, QString> item_errors_;
  std::vector<int> saved_contour_frames_;  // contours.json's keyframes[i] → frame, of the last save
  bool shafts_read_ = false;  // annotations/shafts.json read (or absent) at Load: ours to rewrite
  int width_ = 0, height_ = 0;
};

}  // namespace resectar::ui
