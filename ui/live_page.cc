#include "ui/live_page.h"

#include <chrono>

#include <QHBoxLayout>
#include <QKeyEvent>
#include <QLabel>
#include <QPainter>
#include <QPointer>
#include <QPushButton>
#include <QVBoxLayout>

#include "core/base/error.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"
#include "core/track/live.h"
#include "ui/options_form.h"

namespace resectar::ui {

FrameView::FrameView(QWidget* parent) : QWidget(parent) {
  setMinimumSize(320, 180);
  setAttribute(Qt::WA_OpaquePaintEvent);
}

void FrameView::SetFrame(QImage image) {
  image_ = std::move(image);
  update();
}

QRect FrameView::ImageRect() const {
  if (image_.isNull()) return QRect();
  const QSize s = image_.size().scaled(size(), Qt::KeepAspectRatio);
  return QRect(QPoint((width() - s.width()) / 2, (height() - s.height()) / 2), s);
}

void FrameView::paintEvent(QPaintEvent*) {
  QPainter p(this);
  p.fillRect(rect(), Qt::black);
  if (!image_.isNull()) {
    // Nearest-neighbour scaling: 3.1–3.3 ms for a 1280×720 frame (copy + paint) under Xvfb, against
    // 5.7 ms with SmoothPixmapTransform; at the monitor's near 1:1 scale the difference is not seen.
    p.setRenderHint(QPainter::SmoothPixmapTransform, false);
    p.drawImage(ImageRect(), image_);
  }
}

struct LivePage::Session {
  track::LiveCase live;
  std::unique_ptr<track::Tracker> tracker;
  std::unique_ptr<guide::OverlayRenderer> renderer;
  int overlay_version = -1;  // of the options the renderer was built with
  std::string live_video;    // case-relative
};

QImage ToQImage(const cv::Mat& bgr) {
  return QImage(bgr.data, bgr.cols, bgr.rows, static_cast<int>(bgr.step), QImage::Format_BGR888).copy();
}

namespace {

LiveFrame TrackAndDraw(track::Tracker& tracker, guide::OverlayRenderer& renderer, const cv::Mat& frame, int index) {
  const auto t0 = std::chrono::steady_clock::now();
  LiveFrame f;
  f.index = index;
  f.tracked = tracker.Track(frame);
  f.composited = frame.clone();
  guide::OverlayStatus st;
  st.confident = f.tracked.status == track::TrackStatus::kTracking;
  st.text = track::StatusText(f.tracked);
  renderer.Draw(&f.composited, f.tracked.camera_from_reference, st);
  f.latency_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return f;
}
}  // namespace

LivePage::LivePage(QWidget* parent) : QWidget(parent) {
  setFocusPolicy(Qt::StrongFocus);
  auto* layout = new QVBoxLayout(this);
  chrome_ = new QWidget;
  auto* top = new QVBoxLayout(chrome_);
  top->setContentsMargins(0, 0, 0, 0);
  top->addWidget(new QLabel("<h2>Live AR</h2>"));
  missing_ = new QLabel;
  missing_->setStyleSheet("color: #c0392b; font-weight: bold;");
  top->addWidget(missing_);
  auto* buttons = new QHBoxLayout;
  play_ = new QPushButton("Play the live video");
  play_->setObjectName("play");
  auto* pause = new QPushButton("Pause (Space)");
  auto* surgeon = new QPushButton("Surgeon mode (F11)");
  buttons->addWidget(play_);
  buttons->addWidget(pause);
  buttons->addWidget(surgeon);
  buttons->addStretch(1);
  top->addLayout(buttons);
  layout->addWidget(chrome_);
  auto* middle = new QHBoxLayout;
  view_ = new FrameView;
  middle->addWidget(view_, 1);
  // Layer toggles, opacities and the port, from the overlay's declared options.
  track::DeclareOverlayOptions(overlay_set_, gui_overlay_);
  shared_overlay_ = gui_overlay_;
  controls_ = new QWidget;
  controls_->setFixedWidth(330);
  auto* controls_layout = new QVBoxLayout(controls_);
  controls_layout->addWidget(new QLabel("<b>Layers</b>"));
  controls_layout->addWidget(new OptionsForm(&overlay_set_, [this](const std::string& error) {
    if (!error.empty()) return;
    std::lock_guard<std::mutex> lock(overlay_mutex_);
    shared_overlay_ = gui_overlay_;
    ++overlay_version_;
  }));
  controls_layout->addStretch(1);
  middle->addWidget(controls_);
  layout->addLayout(middle, 1);
  status_ = new QLabel("not started");
  status_->setObjectName("live-status");
  layout->addWidget(status_);
  connect(play_, &QPushButton::clicked, this, [this] { Start(); });
  connect(pause, &QPushButton::clicked, this, [this] { TogglePause(); });
  connect(surgeon, &QPushButton::clicked, this, [this] { ToggleSurgeonMode(); });
}

LivePage::~LivePage() { Stop(); }

void LivePage::SetCase(const fs::path& case_dir) {
  Stop();
  case_dir_ = case_dir;
  session_.reset();
}

void LivePage::SetMissing(const std::string& missing) {
  missing_->setText(missing.empty() ? QString() : "Cannot run yet: " + QString::fromStdString(missing));
  play_->setEnabled(missing.empty());
}

void LivePage::EnsureSession() {
  if (session_) return;
  auto s = std::make_unique<Session>();
  s->live = track::LoadLiveCase(case_dir_);
  track::FeatureDatabase db = track::BuildCaseDatabase(case_dir_, s->live, {});
  s->tracker = std::make_unique<track::Tracker>(std::move(db), s->live.camera);
  s->live_video = io::LoadCase(case_dir_).live_video;
  session_ = std::move(s);
  UpdateRenderer();
}

void LivePage::UpdateRenderer() {
  const int version = overlay_version_;
  if (session_->renderer && session_->overlay_version == version) return;
  guide::OverlayOptions options;
  {
    std::lock_guard<std::mutex> lock(overlay_mutex_);
    options = shared_overlay_;
  }
  session_->renderer = std::make_unique<guide::OverlayRenderer>(session_->live.scene, session_->live.camera, options);
  session_->overlay_version = version;
}

void LivePage::Present(const LiveFrame& f, double fps) {
  view_->SetFrame(f.image.isNull() ? ToQImage(f.composited) : f.image);
  const bool confident = f.tracked.status == track::TrackStatus::kTracking;
  QString text = QString("frame %1 · %2 · %3 ms").arg(f.index).arg(QString::fromStdString(track::StatusText(f.tracked))).arg(f.latency_ms, 0, 'f', 1);
  if (fps > 0) text += QString(" · %1 fps").arg(fps, 0, 'f', 1);
  if (!confident) text = "NO OVERLAY — " + text;
  status_->setText(text);
  status_->setStyleSheet(confident ? "color: #1e8449; font-size: 15px;"
                                   : "color: white; background: #c0392b; font-size: 22px; font-weight: bold;");
}

LiveFrame LivePage::ShowFrame(int index) {
  Stop();
  EnsureSession();
  io::VideoReader video = io::VideoReader::OpenFile(case_dir_ / session_->live_video);
  video.Seek(index);
  cv::Mat frame;
  if (!video.Read(&frame)) throw base::InputError("frame " + std::to_string(index) + " is past the end of the live video");
  session_->tracker->Reset();
  UpdateRenderer();
  LiveFrame f = TrackAndDraw(*session_->tracker, *session_->renderer, frame, index);
  Present(f, 0.0);
  return f;
}

bool LivePage::Start(const std::string& video) {
  if (running() || case_dir_.empty()) return false;
  try {
    EnsureSession();
  } catch (const base::Error& e) {
    status_->setText(QString::fromStdString(std::string("cannot track: ") + e.what()));
    return false;
  }
  stop_ = false;
  paused_ = false;
  worker_ = std::thread([this, video] { Loop(video); });
  return true;
}

void LivePage::Loop(std::string video_path) {
  QPointer<LivePage> self(this);
  try {
    io::VideoReader video = io::VideoReader::OpenFile(video_path.empty() ? case_dir_ / session_->live_video : fs::path(video_path));
    session_->tracker->Reset();
    cv::Mat frame;
    int index = 0;
    auto t0 = std::chrono::steady_clock::now();
    while (!stop_ && video.Read(&frame)) {
      while (paused_ && !stop_) std::this_thread::sleep_for(std::chrono::milliseconds(20));
      UpdateRenderer();
      auto f = std::make_unique<LiveFrame>(TrackAndDraw(*session_->tracker, *session_->renderer, frame, index++));
      f->image = ToQImage(f->composited);  // here, not on the GUI thread
      const double fps = index / std::max(1e-9, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      {
        std::lock_guard<std::mutex> lock(latest_mutex_);
        latest_ = std::move(f);
      }
      // The newest frame only: a frame the GUI has not taken yet is replaced, not queued.
      if (!frame_pending_.exchange(true)) {
        QMetaObject::invokeMethod(
            this,
            [self, fps] {
              if (!self) return;
              std::unique_ptr<LiveFrame> f;
              {
                std::lock_guard<std::mutex> lock(self->latest_mutex_);
                f = std::move(self->latest_);
              }
              self->frame_pending_ = false;
              if (f) self->Present(*f, fps);
            },
            Qt::QueuedConnection);
      }
    }
  } catch (const base::Error& e) {
    const std::string message = e.what();
    QMetaObject::invokeMethod(
        this, [self, message] { if (self) self->status_->setText(QString::fromStdString("stopped: " + message)); },
        Qt::QueuedConnection);
  }
}

void LivePage::Stop() {
  stop_ = true;
  if (worker_.joinable()) worker_.join();
}

void LivePage::TogglePause() { paused_ = !paused_; }

void LivePage::ToggleSurgeonMode() {
  QWidget* top = window();
  const bool surgeon = !top->isFullScreen();
  chrome_->setVisible(!surgeon);
  controls_->setVisible(!surgeon);
  if (on_surgeon_mode) on_surgeon_mode(surgeon);
  if (surgeon) {
    top->showFullScreen();
  } else {
    top->showNormal();
  }
}

void LivePage::keyPressEvent(QKeyEvent* event) {
  if (event->key() == Qt::Key_Space) {
    TogglePause();
  } else if (event->key() == Qt::Key_F11) {
    ToggleSurgeonMode();
  } else {
    QWidget::keyPressEvent(event);
  }
}

}  // namespace resectar::ui
