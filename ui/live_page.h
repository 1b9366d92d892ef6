// The Live AR step (issue 9): the surgeon's monitor. The live video (the case's, another file or
// a camera) tracked frame by frame by the same Tracker and composited by the same
// OverlayRenderer as `track` and `overlay`; the composited frame is shown as an image (a
// QImage painted scaled to fit, aspect kept — a VTK image actor costs ~58 ms a frame under
// llvmpipe, a raster paint ~1.4 ms), with a status line and a big red NO OVERLAY when the pose
// is not confident. The loop runs on a worker thread; the GUI shows the newest frame only.
// Space pauses, F11 toggles the surgeon mode (full screen, the video and a minimal status only).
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
  const QImage& frame() const { return image_; }
  // Where the image is drawn in the widget (letterboxed).
  QRect ImageRect() const;

 protected:
  void paintEvent(QPaintEvent* event) override;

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
  // Called with true when the surgeon mode starts, false when it ends (the window hides its
  // step bar meanwhile).
  std::function<void(bool)> on_surgeon_mode;

 protected:
  void keyPressEvent(QKeyEvent* event) override;

 private:
  struct Session;  // the case's tracker and renderer
  void EnsureSession();
  // Rebuilds the session's renderer when the layer controls changed (worker or GUI thread).
  void UpdateRenderer();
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
};

}  // namespace resectar::ui
