#include "ui/live_page.h"

#include <chrono>

#include <QHBoxLayout>
#include <QInputDialog>
#include <QLineEdit>
#include <QMouseEvent>
#include <QKeyEvent>
#include <QLabel>
#include <QPainter>
#include <QPointer>
#include <QCheckBox>
#include <QComboBox>
#include <QFileDialog>
#include <QFileInfo>
#include <QPushButton>
#include <QVBoxLayout>

#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/sha256.h"
#include "core/io/case_manifest.h"
#include "core/io/ports.h"
#include "core/io/video.h"
#include "core/track/live.h"
#include "core/track/safety_layer.h"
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

Eigen::Vector2d FrameView::ImagePixel(const QPoint& at) const {
  const QRect r = ImageRect();
  if (r.isEmpty()) return Eigen::Vector2d(-1, -1);
  const double sx = static_cast<double>(image_.width()) / r.width(), sy = static_cast<double>(image_.height()) / r.height();
  // The widget pixel's centre, in image pixels whose centres are integers.
  return Eigen::Vector2d((at.x() - r.left() + 0.5) * sx - 0.5, (at.y() - r.top() + 0.5) * sy - 0.5);
}

void FrameView::mousePressEvent(QMouseEvent* event) {
  if (event->button() == Qt::LeftButton && on_click && ImageRect().contains(event->pos())) on_click(ImagePixel(event->pos()));
  QWidget::mousePressEvent(event);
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
  guide::OverlayOptions overlay;  // the renderer's
  double fps = 0.0;               // the source's (0: unknown)
  // The stereo layers the case has (safety-volume's, roi-track's alarm), drawn over its own
  // live video as the layer controls ask.
  track::GuidanceLayers layers;
};

// Format_RGB32 is the raster backing store's own format: painting it needs no conversion on the
// GUI thread (a Format_BGR888 image is converted on every paint).
QImage ToQImage(const cv::Mat& bgr) {
  QImage img(bgr.cols, bgr.rows, QImage::Format_RGB32);
  cv::Mat wrap(bgr.rows, bgr.cols, CV_8UC4, img.bits(), static_cast<std::size_t>(img.bytesPerLine()));
  cv::cvtColor(bgr, wrap, cv::COLOR_BGR2BGRA);  // RGB32 is 0xffRRGGBB: B, G, R, A in memory
  return img;
}

namespace {

constexpr int kDisplayHz = 60;  // a monitor's rate: frames beyond it are not painted

LiveFrame TrackAndDraw(track::Tracker& tracker, guide::OverlayRenderer& renderer, const io::CameraIntrinsics& camera,
                       const cv::Mat& frame, int index, const std::vector<track::SessionMarker>& markers,
                       const track::GuidanceLayers* layers, const guide::OverlayOptions& overlay) {
  const auto t0 = std::chrono::steady_clock::now();
  LiveFrame f;
  f.captured = t0;
  f.index = index;
  f.tracked = tracker.Track(frame);
  f.composited = frame.clone();
  guide::OverlayStatus st;
  st.confident = f.tracked.status == track::TrackStatus::kTracking;
  st.text = track::StatusText(f.tracked);
  renderer.Draw(&f.composited, f.tracked.camera_from_reference, st);
  // The surgeon's marker dots, as `replay` draws them (track/session.h).
  if (st.confident) track::DrawSessionMarkers(&f.composited, camera, f.tracked.camera_from_reference, markers, index);
  // The safety layer and the deformation alarm: what the stereo commands recorded for this frame.
  if (layers) layers->Draw(index, &f.composited, nullptr, overlay.safety, overlay.deformation_alarm);
  f.latency_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return f;
}
// The cameras present (/dev/video0..9).
std::vector<int> VideoDevices() {
  std::vector<int> devices;
  for (int i = 0; i < 10; ++i) {
    std::error_code ec;
    if (fs::exists("/dev/video" + std::to_string(i), ec)) devices.push_back(i);
  }
  return devices;
}
}  // namespace

std::string LiveSource::Describe() const {
  if (device >= 0) return "camera /dev/video" + std::to_string(device);
  return file.empty() ? "the case's live video" : file;
}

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
  auto* record = new QPushButton("● Record");
  record->setObjectName("record");
  record->setCheckable(true);
  record->setToolTip("Record the session (poses, what is shown, layer changes, notes, marker dots) into sessions/<UTC>/ "
                     "for Replay; while recording, a click on the video places a marker dot on the organ");
  record_ = record;
  connect(record, &QPushButton::toggled, this, [this](bool on) { SetRecording(on); });
  auto* note = new QPushButton("Note…");
  note->setObjectName("note");
  connect(note, &QPushButton::clicked, this, [this] {
    bool ok = false;
    const QString text = QInputDialog::getText(this, "Session note", "Note:", QLineEdit::Normal, QString(), &ok);
    if (ok && !text.trimmed().isEmpty() && !AddNote(text.trimmed().toStdString())) status_->setText("Not recording: the note was not kept");
  });
  source_box_ = new QComboBox;
  source_box_->setObjectName("source");
  source_box_->addItem("The case's live video", -1);
  source_box_->addItem("Another video file…", -2);
  for (int d : VideoDevices()) source_box_->addItem(QString("Camera /dev/video%1").arg(d), d);
  connect(source_box_, qOverload<int>(&QComboBox::activated), this, [this](int i) { ChooseSource(i); });
  buttons->addWidget(new QLabel("Source:"));
  buttons->addWidget(source_box_);
  buttons->addWidget(play_);
  buttons->addWidget(pause);
  buttons->addWidget(surgeon);
  auto* real_time = new QCheckBox("Real time");
  real_time->setObjectName("real-time");
  real_time->setChecked(true);
  real_time->setToolTip("A video file plays at its own frame rate, as a camera delivers frames; off: as fast as it is tracked.");
  connect(real_time, &QCheckBox::toggled, this, [this](bool on) { real_time_ = on; });
  buttons->addWidget(real_time);
  buttons->addWidget(record);
  buttons->addWidget(note);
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
  layers_form_ = new OptionsForm(&overlay_set_, [this](const std::string& error) {
    if (!error.empty()) return;
    std::lock_guard<std::mutex> lock(overlay_mutex_);
    shared_overlay_ = gui_overlay_;
    ++overlay_version_;
  });
  controls_layout->addWidget(layers_form_);
  controls_layout->addStretch(1);
  middle->addWidget(controls_);
  layout->addLayout(middle, 1);
  status_ = new QLabel("not started");
  status_->setObjectName("live-status");
  // A fixed box: a new text each frame must not re-layout the window.
  status_->setSizePolicy(QSizePolicy::Ignored, QSizePolicy::Fixed);
  status_->setFixedHeight(40);
  layout->addWidget(status_);
  connect(play_, &QPushButton::clicked, this, [this] { Start(); });
  view_->on_click = [this](const Eigen::Vector2d& px) {
    const std::string why = PlaceMarker(px);
    if (!why.empty()) status_->setText(QString::fromStdString("No marker: " + why));
  };
  connect(pause, &QPushButton::clicked, this, [this] { TogglePause(); });
  connect(surgeon, &QPushButton::clicked, this, [this] { ToggleSurgeonMode(); });
}

LivePage::~LivePage() { Stop(); }

void LivePage::SetCase(const fs::path& case_dir) {
  Stop();
  case_dir_ = case_dir;
  session_.reset();
  // The port: every port's rings, or one of the case's ports.
  std::vector<std::pair<std::string, QString>> ports = {{"", "every port"}};
  try {
    const io::CaseManifest m = io::LoadCase(case_dir);
    if (!m.ports.empty() && fs::exists(case_dir / m.ports))
      for (const auto& p : io::ReadPorts(case_dir / m.ports).ports) ports.emplace_back(p.name, QString::fromStdString(p.name));
  } catch (const std::exception&) {
    // no ports to offer: the rings are every port's (the overlay says why it draws none)
  }
  layers_form_->SetChoices("port", ports);
  // The safety layer is on when the case has a safety-volume result to show.
  if (auto* box = layers_form_->findChild<QCheckBox*>("option-safety")) box->setChecked(track::SafetyLayer::Available(case_dir));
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
  s->layers = track::GuidanceLayers(case_dir_, true, true);
  session_ = std::move(s);
  UpdateRenderer();
}

bool LivePage::UpdateRenderer() {
  const int version = overlay_version_;
  if (session_->renderer && session_->overlay_version == version) return false;
  guide::OverlayOptions options;
  {
    std::lock_guard<std::mutex> lock(overlay_mutex_);
    options = shared_overlay_;
  }
  session_->renderer = std::make_unique<guide::OverlayRenderer>(session_->live.scene, session_->live.camera, options);
  session_->overlay_version = version;
  session_->overlay = options;
  return true;
}

void LivePage::SetRecording(bool on) {
  if (record_->isChecked() != on) {
    const QSignalBlocker block(record_);
    record_->setChecked(on);
  }
  record_wanted_ = on;
  if (on && !running()) Start();
}

fs::path LivePage::session_dir() const {
  std::lock_guard<std::mutex> lock(recording_mutex_);
  return session_dir_;
}

bool LivePage::AddNote(const std::string& text) {
  std::lock_guard<std::mutex> lock(recording_mutex_);
  if (!recorder_) return false;
  recorder_->AddEvent({recorder_->Elapsed(), recorder_->frames(), "note", {{"text", text}}});
  return true;
}

std::string LivePage::PlaceMarker(const Eigen::Vector2d& pixel) {
  if (!session_) return "nothing is being tracked";
  {
    std::lock_guard<std::mutex> lock(recording_mutex_);
    if (!recorder_) return "markers are placed while recording (press Record)";
  }
  if (!shown_confident_) return "the frame on screen has no confident pose";
  guide::OverlayOptions overlay;
  {
    std::lock_guard<std::mutex> lock(overlay_mutex_);
    overlay = shared_overlay_;
  }
  const auto m = track::MarkerAt(session_->live.scene, session_->live.camera, shown_pose_, pixel, overlay, shown_index_);
  if (!m) return "the click is not on the organ";
  std::lock_guard<std::mutex> lock(recording_mutex_);
  pending_markers_.push_back(*m);
  return "";
}

void LivePage::RecordingStep(int index, const LiveSource& source, bool renderer_changed) {
  std::lock_guard<std::mutex> lock(recording_mutex_);
  if (record_wanted_ && !recorder_) {
    track::SessionHeader h = track::NewSessionHeader(case_dir_, session_->overlay);
    h.fps = session_->fps > 0 ? session_->fps : 25.0;
    h.width = session_->live.camera.width;
    h.height = session_->live.camera.height;
    if (source.device >= 0) {
      h.source_kind = "camera";
      h.camera = source.device;
    } else {
      const fs::path p = fs::absolute(source.file.empty() ? case_dir_ / session_->live_video : fs::path(source.file)).lexically_normal();
      std::error_code ec;
      h.video = base::IsInside(p, case_dir_) ? fs::relative(p, case_dir_, ec).generic_string() : p.string();
      h.video_sha256 = base::Sha256File(p);
    }
    recorder_ = std::make_shared<track::SessionRecorder>(case_dir_, h);
    session_dir_ = recorder_->dir();
    markers_.clear();
    pending_markers_.clear();
  } else if (!record_wanted_ && recorder_) {
    recorder_->Finish();
    recorder_.reset();
    markers_.clear();
    pending_markers_.clear();
  }
  if (!recorder_) return;
  if (renderer_changed && index > 0) {
    recorder_->AddEvent({recorder_->Elapsed(), index, "settings", {{"overlay", track::OverlaySettingsJson(session_->overlay)}, {"change", "layers"}}});
  }
  for (track::SessionMarker m : pending_markers_) {
    const int clicked_on = m.frame;
    m.frame = index;  // drawn from this frame on
    markers_.push_back(m);
    recorder_->AddEvent({recorder_->Elapsed(), index, "marker",
                         {{"pixel", {m.pixel.x(), m.pixel.y()}}, {"point_mm", {m.point_mm.x(), m.point_mm.y(), m.point_mm.z()}},
                          {"ring_distance_mm", m.ring_distance_mm}, {"tumour", m.tumour}, {"clicked_on_frame", clicked_on}}});
  }
  pending_markers_.clear();
}

void LivePage::ChooseSource(int index) {
  const int data = source_box_->itemData(index).toInt();
  if (data == -2) {
    const QString file = QFileDialog::getOpenFileName(this, "Live video", QString::fromStdString(case_dir_.string()),
                                                      "Videos (*.mp4 *.avi *.mkv *.mov *.m4v *.webm *.mpg)");
    if (file.isEmpty()) {
      source_box_->setCurrentIndex(0);
      source_ = {};
      return;
    }
    source_ = {file.toStdString(), -1};
    source_box_->setItemText(index, "File: " + QFileInfo(file).fileName());
  } else {
    source_ = {"", data};
  }
}

LiveStats LivePage::stats() const {
  std::lock_guard<std::mutex> lock(stats_mutex_);
  return stats_;
}

void LivePage::Present(const LiveFrame& f, double fps) {
  const auto t_present = std::chrono::steady_clock::now();
  view_->SetFrame(f.image.isNull() ? ToQImage(f.composited) : f.image);
  // The frame's age once painted: read from the source → tracked → composited → on screen.
  view_->repaint();
  const double age = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - f.captured).count();
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.presented;
    stats_.age_ms = age;
    stats_.age_max_ms = std::max(stats_.age_max_ms, age);
  }
  const bool confident = f.tracked.status == track::TrackStatus::kTracking;
  shown_index_ = f.index;
  shown_confident_ = confident;
  shown_pose_ = f.tracked.camera_from_reference;
  QString text = QString("frame %1 · %2 · latency %3 ms · age %4 ms")
                     .arg(f.index)
                     .arg(QString::fromStdString(track::StatusText(f.tracked)))
                     .arg(f.latency_ms, 0, 'f', 1)
                     .arg(age, 0, 'f', 0);
  if (fps > 0) text += QString(" · %1 fps").arg(fps, 0, 'f', 1);
  if (!confident) text = "NO OVERLAY — " + text;
  status_->setText(text);
  // A style sheet costs a re-polish of the label: set it when the state changes only.
  if (status_confident_ != static_cast<int>(confident)) {
    status_confident_ = confident;
    status_->setStyleSheet(confident ? "color: #1e8449; font-size: 15px;"
                                     : "color: white; background: #c0392b; font-size: 22px; font-weight: bold;");
  }
  status_->repaint();
  const double spent = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_present).count();
  std::lock_guard<std::mutex> lock(stats_mutex_);
  stats_.present_ms_total += spent;
  stats_.present_ms_max = std::max(stats_.present_ms_max, spent);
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
  LiveFrame f = TrackAndDraw(*session_->tracker, *session_->renderer, session_->live.camera, frame, index, {}, &session_->layers,
                             session_->overlay);
  Present(f, 0.0);
  return f;
}

bool LivePage::Start(const LiveSource& chosen) {
  if (worker_.joinable() && stats().finished) worker_.join();  // the last video ended: play again
  if (running() || case_dir_.empty()) return false;
  try {
    EnsureSession();
  } catch (const base::Error& e) {
    status_->setText(QString::fromStdString(std::string("cannot track: ") + e.what()));
    return false;
  }
  stop_ = false;
  paused_ = false;
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    stats_ = LiveStats();
  }
  const LiveSource source = chosen.file.empty() && chosen.device < 0 ? source_ : chosen;
  worker_ = std::thread([this, source] { Loop(source); });
  return true;
}

void LivePage::Loop(LiveSource source) {
  QPointer<LivePage> self(this);
  try {
    io::VideoReader video = source.device >= 0 ? io::VideoReader::OpenDevice(source.device)
                                               : io::VideoReader::OpenFile(source.file.empty() ? case_dir_ / session_->live_video
                                                                                               : fs::path(source.file));
    session_->tracker->Reset();
    const double file_fps = video.is_device() ? 0.0 : video.info().fps;
    // The stereo layers belong to the case's own live video's frames.
    const bool case_video = source.device < 0 && (source.file.empty() || track::IsCaseLiveVideo(case_dir_, io::LoadCase(case_dir_), source.file));
    session_->fps = video.info().fps;
    cv::Mat frame;
    int index = 0;
    const auto t0 = std::chrono::steady_clock::now();
    auto last_post = t0 - std::chrono::seconds(1);
    // Paint no faster than the monitor, nor than the source delivers frames: a file tracked faster
    // than real time still shows its frame rate.
    const double display_hz = file_fps > 0 ? std::min<double>(kDisplayHz, file_fps) : kDisplayHz;
    const auto display_period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(0.95 / display_hz));
    // The newest frame only: a frame the GUI has not taken yet is replaced, not queued; and at
    // most kDisplayHz a second, a monitor's rate (painting costs the tracker CPU on small machines).
    auto post = [&](double fps) {
      if (frame_pending_.exchange(true)) return;
      last_post = std::chrono::steady_clock::now();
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
    };
    double fps = 0.0;
    while (!stop_ && video.Read(&frame)) {
      while (paused_ && !stop_) std::this_thread::sleep_for(std::chrono::milliseconds(20));
      // A file plays at its own frame rate in real time (as a camera would deliver it).
      if (real_time_ && file_fps > 0) std::this_thread::sleep_until(t0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(index / file_fps)));
      const bool changed = UpdateRenderer();
      RecordingStep(index, source, changed);
      std::shared_ptr<track::SessionRecorder> recorder;
      std::vector<track::SessionMarker> markers;
      {
        std::lock_guard<std::mutex> lock(recording_mutex_);
        recorder = recorder_;
        markers = markers_;
      }
      auto f = std::make_unique<LiveFrame>(
          TrackAndDraw(*session_->tracker, *session_->renderer, session_->live.camera, frame, index, markers,
                       case_video ? &session_->layers : nullptr, session_->overlay));
      if (recorder) {
        if (source.device >= 0) recorder->AddSourceFrame(frame);  // the raw frame (TrackAndDraw drew on a copy)
        const double wall = recorder->Elapsed();
        recorder->AddFrame(track::SessionFrame::Of(index, file_fps > 0 ? index / file_fps : wall, wall, f->tracked, f->latency_ms,
                                                   track::ImageFingerprint(f->composited)));
      }
      ++index;
      fps = index / std::max(1e-9, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      {
        std::lock_guard<std::mutex> lock(stats_mutex_);
        stats_.processed = index;
        stats_.fps = fps;
      }
      const bool due = std::chrono::steady_clock::now() - last_post >= display_period;
      if (due && !frame_pending_) f->image = ToQImage(f->composited);  // here, not on the GUI thread
      {
        std::lock_guard<std::mutex> lock(latest_mutex_);
        latest_ = std::move(f);
      }
      if (due) post(fps);
    }
    {
      std::lock_guard<std::mutex> lock(latest_mutex_);
      if (latest_ && latest_->image.isNull()) latest_->image = ToQImage(latest_->composited);
    }
    post(fps);  // the last frame
    {
      // The source ended (or Stop): a recording ends with it.
      std::lock_guard<std::mutex> lock(recording_mutex_);
      if (recorder_) {
        recorder_->Finish();
        recorder_.reset();
      }
    }
    record_wanted_ = false;
    QMetaObject::invokeMethod(this, [self] { if (self) self->SetRecording(false); }, Qt::QueuedConnection);
    std::lock_guard<std::mutex> lock(stats_mutex_);
    stats_.finished = true;
  } catch (const base::Error& e) {
    {
      std::lock_guard<std::mutex> lock(recording_mutex_);
      recorder_.reset();  // cut short: kept to its last frame
    }
    record_wanted_ = false;
    {
      std::lock_guard<std::mutex> lock(stats_mutex_);
      stats_.finished = true;
    }
    const std::string message = source.Describe() + ": " + e.what();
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
  } else if (event->key() == Qt::Key_Escape && window()->isFullScreen()) {
    ToggleSurgeonMode();  // Esc leaves the surgeon mode
  } else {
    QWidget::keyPressEvent(event);
  }
}

}  // namespace resectar::ui
