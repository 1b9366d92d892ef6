// The Live AR step (issue 9): the surgeon's monitor. The live video (the case's, another file or
// a camera) tracked frame by frame by the same Tracker and composited by the same
// OverlayRenderer as `track` and `overlay`; the composited frame is shown as an image (a
// QImage painted scaled to fit, aspect kept — a VTK image actor costs ~58 ms a frame under
// llvmpipe, a raster paint ~1.4 ms), with a status line and a big red NO OVERLAY when the pose
// is not confident. The loop runs on a worker thread; the GUI shows the newest frame only.
// Space pauses, F11 toggles the surgeon mode (full screen, the video and a minimal status only).
// Record (issue 10) writes the session into CASE/sessions/<UTC>/ (core/track/session.h) from the
// next frame on: each frame's pose and the fingerprint of what was painted, every layer change
// as it takes effect, notes, and marker dots — a click on the video while recording places one
// on the organ surface under it, drawn from the next frame on, with its distance to the ring.
#pragma once

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <QImage>
#include <QWidget>

#include "core/base/option_set.h"
#include "core/guide/overlay.h"
#include "core/track/session.h"
#include "core/track/tracker.h"

class QComboBox;
class QLabel;
class QPushButton;

namespace resectar::ui {

namespace fs = std::filesystem;

class OptionsForm;

// A deep copy of a BGR image as a QImage.
QImage ToQImage(const cv::Mat& bgr);

// Paints an image scaled to fit, aspect kept, on black.
class FrameView : public QWidget {
 public:
  explicit FrameView(QWidget* parent = nullptr);
  void SetFrame(QImage image);
  // A left click on the image: the image pixel under it (OpenCV convention).
  std::function<void(const Eigen::Vector2d&)> on_click;
  Eigen::Vector2d ImagePixel(const QPoint& widget_position) const;
  const QImage& frame() const { return image_; }
  // Where the image is drawn in the widget (letterboxed).
  QRect ImageRect() const;

 protected:
  void paintEvent(QPaintEvent* event) override;
  void mousePressEvent(QMouseEvent* event) override;

 private:
  QImage image_;
};

// One tracked, composited frame.
struct LiveFrame {
  int index = -1;
  cv::Mat composited;  // BGR, the video's size
  QImage image;        // the same, ready to paint (made on the worker thread)
  track::TrackResult tracked;
  double latency_ms = 0.0;  // tracking + compositing
  std::chrono::steady_clock::time_point captured;  // when the frame was read from the source
};

// Where the live frames come from.
struct LiveSource {
  std::string file;  // a video file; empty with device < 0: the case's live video
  int device = -1;   // /dev/videoN
  std::string Describe() const;
};

// What the loop measured since Start (for the status line and the fps figure of the note).
struct LiveStats {
  int processed = 0;     // frames tracked and composited
  int presented = 0;     // frames painted (the newest only: fewer when the GUI is slower)
  double fps = 0.0;      // processed per second
  double age_ms = 0.0;   // the last presented frame's age: read → on screen
  double age_max_ms = 0.0;
  double present_ms_total = 0.0;  // GUI-thread time in Present (paint, status line)
  double present_ms_max = 0.0;
  bool finished = false;  // the source ended (files)
};

class LivePage : public QWidget {
 public:
  explicit LivePage(QWidget* parent = nullptr);
  ~LivePage() override;

  void SetCase(const fs::path& case_dir);
  void SetMissing(const std::string& missing);
  // Plays the case's live video (or another file, or a camera) from the start on the worker
  // thread.
  bool Start(const LiveSource& source = {});
  LiveStats stats() const;
  // Files play at their frame rate (default) or as fast as they are tracked (measurements).
  void SetRealTime(bool on) { real_time_ = on; }
  void Stop();
  void TogglePause();
  void ToggleSurgeonMode();
  bool running() const { return worker_.joinable(); }
  // Tracks and shows frame `index` of the live video synchronously (for --frame and tests);
  // throws base::Error for a case that cannot be tracked.
  LiveFrame ShowFrame(int index);
  FrameView* view() const { return view_; }
  const QLabel* status() const { return status_; }
  // Recording: on from the next frame (Start()s the video when stopped), off at the next frame.
  void SetRecording(bool on);
  bool recording() const { return record_wanted_; }
  // The folder of the session being (or last) recorded; empty before any.
  fs::path session_dir() const;
  // A marker at an image pixel of the frame on screen (what a click on the video does while
  // recording); "" or why none was placed.
  std::string PlaceMarker(const Eigen::Vector2d& pixel);
  // The frame on screen: its index and pose; true when the pose is confident.
  bool ShownFrame(int* index, Eigen::Isometry3d* camera_from_reference) const {
    *index = shown_index_;
    *camera_from_reference = shown_pose_;
    return shown_confident_;
  }
  // A free-text note in the session being recorded.
  bool AddNote(const std::string& text);
  // Called with true when the surgeon mode starts, false when it ends (the window hides its
  // step bar meanwhile).
  std::function<void(bool)> on_surgeon_mode;

 protected:
  void keyPressEvent(QKeyEvent* event) override;

 private:
  struct Session;  // the case's tracker and renderer
  void EnsureSession();
  // Rebuilds the session's renderer when the layer controls changed (worker or GUI thread);
  // true when it did.
  bool UpdateRenderer();
  // The worker's recording step at frame `index`: starts or finishes the recorder as asked,
  // takes the markers placed since the last frame (they show from this frame on).
  void RecordingStep(int index, const LiveSource& source, bool renderer_changed);
  void Present(const LiveFrame& f, double fps);
  void Loop(LiveSource source);
  void ChooseSource(int index);

  fs::path case_dir_;
  std::unique_ptr<Session> session_;
  std::thread worker_;
  std::atomic<bool> stop_{false}, paused_{false}, real_time_{true};
  std::mutex latest_mutex_;
  std::unique_ptr<LiveFrame> latest_;
  std::atomic<bool> frame_pending_{false};
  FrameView* view_;
  QLabel* status_;
  int status_confident_ = -1;  // the state the status line's style is for
  QLabel* missing_;
  QPushButton* play_;
  QComboBox* source_box_;
  LiveSource source_;
  mutable std::mutex stats_mutex_;
  LiveStats stats_;
  QWidget* chrome_;
  QWidget* controls_;
  OptionsForm* layers_form_;
  // The layer controls: the form edits gui_overlay_ (GUI thread); each change is copied to
  // shared_overlay_ under the mutex and bumps the version the renderer is rebuilt for.
  guide::OverlayOptions gui_overlay_, shared_overlay_;
  base::OptionSet overlay_set_{"overlay"};
  std::mutex overlay_mutex_;
  std::atomic<int> overlay_version_{0};
  // Recording: the recorder and the markers belong to the worker; the GUI thread asks for them
  // through record_wanted_ and pending_markers_ (under recording_mutex_).
  std::atomic<bool> record_wanted_{false};
  mutable std::mutex recording_mutex_;
  std::shared_ptr<track::SessionRecorder> recorder_;
  fs::path session_dir_;
  std::vector<track::SessionMarker> markers_, pending_markers_;
  // The frame on screen (for a marker's click).
  int shown_index_ = -1;
  bool shown_confident_ = false;
  Eigen::Isometry3d shown_pose_ = Eigen::Isometry3d::Identity();
  QPushButton* record_ = nullptr;
};

}  // namespace resectar::ui
