#include "ui/replay_page.h"

#include <algorithm>
#include <cmath>

#include <QCheckBox>
#include <QComboBox>
#include <QFileDialog>
#include <QGroupBox>
#include <QHBoxLayout>
#include <QHeaderView>
#include <QLabel>
#include <QListWidget>
#include <QMouseEvent>
#include <QPainter>
#include <QPushButton>
#include <QSplitter>
#include <QTableWidget>
#include <QTimer>
#include <QVBoxLayout>

#include "core/base/error.h"
#include "core/eval/study.h"
#include "ui/live_page.h"

namespace resectar::ui {

namespace {

QColor EventColour(const std::string& type) {
  if (type == "marker") return QColor(0, 220, 255);
  if (type == "note") return QColor(241, 196, 15);
  return QColor(52, 152, 219);  // settings
}

}  // namespace

// ---------------------------------------------------------------- timeline

TimelineBar::TimelineBar(QWidget* parent) : QWidget(parent) {
  setMinimumHeight(34);
  setMaximumHeight(34);
  setObjectName("timeline");
}

void TimelineBar::SetSession(int first_frame, int last_frame, std::vector<std::pair<int, std::string>> events) {
  first_ = first_frame;
  last_ = std::max(first_frame, last_frame);
  events_ = std::move(events);
  update();
}

void TimelineBar::SetPosition(int frame) {
  position_ = frame;
  update();
}

int TimelineBar::XOf(int frame) const {
  const int margin = 8;
  const double f = last_ > first_ ? static_cast<double>(frame - first_) / (last_ - first_) : 0.0;
  return margin + static_cast<int>(std::lround(std::clamp(f, 0.0, 1.0) * (width() - 2 * margin)));
}

void TimelineBar::paintEvent(QPaintEvent*) {
  QPainter p(this);
  p.fillRect(rect(), QColor(31, 42, 54));
  p.fillRect(QRect(XOf(first_), 14, XOf(last_) - XOf(first_), 6), QColor(90, 100, 112));
  for (const auto& [frame, type] : events_) {
    p.setPen(QPen(EventColour(type), 3));
    p.drawLine(XOf(frame), 4, XOf(frame), 30);
  }
  p.setPen(QPen(Qt::white, 2));
  p.drawLine(XOf(position_), 0, XOf(position_), height());
}

void TimelineBar::mousePressEvent(QMouseEvent* e) {
  if (!on_seek || last_ <= first_) return;
  // A click within 5 px of an event tick jumps to the event; elsewhere it seeks there.
  for (const auto& [frame, type] : events_) {
    if (std::abs(XOf(frame) - e->pos().x()) <= 5) {
      on_seek(frame);
      return;
    }
  }
  const int margin = 8;
  const double f = std::clamp(static_cast<double>(e->pos().x() - margin) / std::max(1, width() - 2 * margin), 0.0, 1.0);
  on_seek(first_ + static_cast<int>(std::lround(f * (last_ - first_))));
}

// ---------------------------------------------------------------- page

ReplayPage::ReplayPage(QWidget* parent) : QWidget(parent) {
  auto* layout = new QVBoxLayout(this);
  layout->addWidget(new QLabel("<h2>Replay</h2>"));
  auto* top = new QHBoxLayout;
  top->addWidget(new QLabel("Session:"));
  sessions_ = new QComboBox;
  sessions_->setObjectName("sessions");
  sessions_->setMinimumWidth(260);
  top->addWidget(sessions_);
  auto* open_study = new QPushButton("Open study…");
  open_study->setObjectName("open-study");
  top->addWidget(open_study);
  info_ = new QLabel;
  info_->setObjectName("replay-info");
  info_->setWordWrap(true);
  top->addWidget(info_, 1);
  layout->addLayout(top);

  auto* split = new QSplitter;
  auto* left = new QWidget;
  auto* left_layout = new QVBoxLayout(left);
  left_layout->setContentsMargins(0, 0, 0, 0);
  view_ = new FrameView;
  left_layout->addWidget(view_, 1);
  timeline_ = new TimelineBar;
  left_layout->addWidget(timeline_);
  auto* transport = new QHBoxLayout;
  auto* back = new QPushButton("◀ Step");
  back->setObjectName("step-back");
  play_ = new QPushButton("▶ Play");
  play_->setObjectName("replay-play");
  auto* forward = new QPushButton("Step ▶");
  forward->setObjectName("step-forward");
  auto* prev_event = new QPushButton("|◀ Event");
  auto* next_event = new QPushButton("Event ▶|");
  speed_box_ = new QComboBox;
  speed_box_->setObjectName("speed");
  for (double s : {0.25, 0.5, 1.0, 2.0, 4.0}) speed_box_->addItem(QString("%1×").arg(s), s);
  speed_box_->setCurrentIndex(2);
  frame_label_ = new QLabel;
  frame_label_->setObjectName("replay-frame");
  for (QWidget* w : {static_cast<QWidget*>(back), static_cast<QWidget*>(play_), static_cast<QWidget*>(forward),
                     static_cast<QWidget*>(prev_event), static_cast<QWidget*>(next_event)}) {
    transport->addWidget(w);
  }
  transport->addWidget(new QLabel("Speed"));
  transport->addWidget(speed_box_);
  transport->addWidget(frame_label_, 1);
  left_layout->addLayout(transport);
  split->addWidget(left);

  auto* right = new QWidget;
  right->setMaximumWidth(380);
  auto* rl = new QVBoxLayout(right);
  rl->setContentsMargins(0, 0, 0, 0);
  rl->addWidget(new QLabel("<b>Visualisation</b>"));
  visualisation_box_ = new QComboBox;
  visualisation_box_->setObjectName("visualisation");
  visualisation_box_->addItem("As recorded (TAV + blending)", static_cast<int>(track::ReplayVisualisation::kRecorded));
  visualisation_box_->addItem("Tumour blending only (TB)", static_cast<int>(track::ReplayVisualisation::kBlendingOnly));
  visualisation_box_->addItem("None (the video only)", static_cast<int>(track::ReplayVisualisation::kNone));
  rl->addWidget(visualisation_box_);
  auto* layers = new QGroupBox("Layers (as recorded when ticked)");
  auto* ll = new QVBoxLayout(layers);
  const std::pair<const char*, bool track::ReplayLayers::*> toggles[] = {
      {"rings", &track::ReplayLayers::rings},       {"tumours", &track::ReplayLayers::tumours},
      {"margins", &track::ReplayLayers::margin_wireframe}, {"organ wireframe", &track::ReplayLayers::organ_wireframe},
      {"legend", &track::ReplayLayers::legend},     {"marker dots", &track::ReplayLayers::markers}};
  for (const auto& [name, member] : toggles) {
    auto* box = new QCheckBox(name);
    box->setObjectName(QString("replay-layer-") + QString(name).replace(' ', '-'));
    box->setChecked(true);
    const auto m = member;
    connect(box, &QCheckBox::toggled, this, [this, m](bool on) {
      layers_.*m = on;
      Render();
    });
    ll->addWidget(box);
  }
  rl->addWidget(layers);
  rl->addWidget(new QLabel("<b>Events</b> (double-click to jump)"));
  events_ = new QListWidget;
  events_->setObjectName("replay-events");
  rl->addWidget(events_, 1);
  rl->addWidget(new QLabel("<b>Marker dots</b>"));
  markers_ = new QTableWidget(0, 3);
  markers_->setObjectName("replay-markers");
  markers_->setHorizontalHeaderLabels({"frame", "tumour", "to ring [mm]"});
  markers_->horizontalHeader()->setStretchLastSection(true);
  markers_->verticalHeader()->hide();
  markers_->setEditTriggers(QAbstractItemView::NoEditTriggers);
  rl->addWidget(markers_, 1);
  split->addWidget(right);
  split->setStretchFactor(0, 3);
  layout->addWidget(split, 3);

  study_info_ = new QLabel("Open a study file to see its statistics.");
  study_info_->setObjectName("study-info");
  study_info_->setWordWrap(true);
  layout->addWidget(study_info_);
  study_ = new QTableWidget(0, 9);
  study_->setObjectName("study-table");
  study_->setHorizontalHeaderLabels({"participant", "group", "analysed", "negative", "contact", "miss", "excluded",
                                     "negative margins", "95 % CI"});
  study_->horizontalHeader()->setStretchLastSection(true);
  study_->verticalHeader()->hide();
  study_->setEditTriggers(QAbstractItemView::NoEditTriggers);
  study_->setMaximumHeight(170);
  layout->addWidget(study_, 1);

  timer_ = new QTimer(this);
  connect(timer_, &QTimer::timeout, this, [this] {
    if (!player_ || row_ + 1 >= rows()) {
      Pause();
      return;
    }
    ShowRow(row_ + 1);
  });
  connect(play_, &QPushButton::clicked, this, [this] { playing() ? Pause() : Play(); });
  connect(back, &QPushButton::clicked, this, [this] { ShowRow(row_ - 1); });
  connect(forward, &QPushButton::clicked, this, [this] { ShowRow(row_ + 1); });
  auto jump = [this](int dir) {
    if (!player_) return;
    const auto& ev = player_->session().events;
    const int here = player_->session().frames[row_].frame;
    int best = -1;
    for (int i = 0; i < static_cast<int>(ev.size()); ++i) {
      if (dir > 0 ? ev[i].frame > here : ev[i].frame < here) {
        if (best < 0 || (dir > 0 ? ev[i].frame < ev[best].frame : ev[i].frame > ev[best].frame)) best = i;
      }
    }
    if (best >= 0) JumpToEvent(best);
  };
  connect(prev_event, &QPushButton::clicked, this, [jump] { jump(-1); });
  connect(next_event, &QPushButton::clicked, this, [jump] { jump(+1); });
  connect(speed_box_, qOverload<int>(&QComboBox::currentIndexChanged), this,
          [this](int i) { SetSpeed(speed_box_->itemData(i).toDouble()); });
  connect(visualisation_box_, qOverload<int>(&QComboBox::currentIndexChanged), this, [this](int i) {
    visualisation_ = static_cast<track::ReplayVisualisation>(visualisation_box_->itemData(i).toInt());
    Render();
  });
  connect(sessions_, qOverload<int>(&QComboBox::activated), this, [this](int i) {
    const QString dir = sessions_->itemData(i).toString();
    if (!dir.isEmpty()) OpenSession(dir.toStdString());
  });
  connect(events_, &QListWidget::itemDoubleClicked, this, [this](QListWidgetItem* item) { JumpToEvent(events_->row(item)); });
  timeline_->on_seek = [this](int frame) {
    if (!player_) return;
    const auto& f = player_->session().frames;
    const auto it = std::lower_bound(f.begin(), f.end(), frame, [](const track::SessionFrame& a, int b) { return a.frame < b; });
    ShowRow(static_cast<int>(std::min<std::ptrdiff_t>(it - f.begin(), static_cast<std::ptrdiff_t>(f.size()) - 1)));
  };
  connect(open_study, &QPushButton::clicked, this, [this] {
    const QString file = QFileDialog::getOpenFileName(this, "Study file", QString::fromStdString(case_dir_.parent_path().string()),
                                                      "Study (*.json)");
    if (!file.isEmpty()) OpenStudy(file.toStdString());
  });
}

ReplayPage::~ReplayPage() = default;

int ReplayPage::rows() const { return player_ ? static_cast<int>(player_->session().frames.size()) : 0; }
bool ReplayPage::playing() const { return timer_->isActive(); }

void ReplayPage::SetCase(const fs::path& case_dir) {
  Pause();
  case_dir_ = case_dir;
  player_.reset();
  view_->SetFrame(QImage());
  events_->clear();
  markers_->setRowCount(0);
  ListSessions();
}

void ReplayPage::ListSessions() {
  sessions_->clear();
  std::vector<fs::path> found;
  std::error_code ec;
  if (!case_dir_.empty() && fs::is_directory(case_dir_ / "sessions", ec)) {
    for (const auto& e : fs::directory_iterator(case_dir_ / "sessions", ec)) {
      if (fs::exists(e.path() / "session.json", ec)) found.push_back(e.path());
    }
  }
  std::sort(found.rbegin(), found.rend());  // the newest (a UTC stamp) first
  for (const auto& d : found) sessions_->addItem(QString::fromStdString(d.filename().string()), QString::fromStdString(d.string()));
  if (found.empty()) {
    info_->setText("No recorded session in this case yet: press Record in Live AR (or run track --record).");
  } else {
    OpenSession(found.front());
  }
}

std::string ReplayPage::OpenSession(const fs::path& dir) {
  Pause();
  try {
    player_ = std::make_unique<track::SessionPlayer>(dir);
  } catch (const base::Error& e) {
    player_.reset();
    info_->setText(QString("Cannot replay ") + QString::fromStdString(dir.string()) + ": " + e.what());
    return e.what();
  }
  const track::RecordedSession& s = player_->session();
  QString text = QString("%1 frames from %2, started %3 UTC%4")
                     .arg(s.frames.size())
                     .arg(QString::fromStdString(s.header.source_kind == "camera" ? "camera " + std::to_string(s.header.camera)
                                                                                   : s.header.video))
                     .arg(QString::fromStdString(s.header.started_utc))
                     .arg(s.cut_short ? " — cut short: replayed up to its last complete frame" : "");
  for (const auto& w : player_->warnings()) {
    if (w.find("cut short") == std::string::npos) text += "\n" + QString::fromStdString(w);
  }
  info_->setText(text);
  std::vector<std::pair<int, std::string>> ticks;
  events_->clear();
  for (const auto& e : s.events) {
    ticks.emplace_back(e.frame, e.type);
    QString what = QString::fromStdString(e.type);
    if (e.type == "note") what += ": " + QString::fromStdString(e.data.value("text", ""));
    if (e.type == "settings") what += ": " + QString::fromStdString(e.data.value("change", ""));
    if (e.type == "marker") {
      what += QString(" (%1, %2 mm to the ring)")
                  .arg(QString::fromStdString(e.data.value("tumour", "")))
                  .arg(e.data.value("ring_distance_mm", -1.0), 0, 'f', 1);
    }
    auto* item = new QListWidgetItem(QString("frame %1 · %2").arg(e.frame).arg(what), events_);
    item->setForeground(EventColour(e.type).darker(130));
  }
  markers_->setRowCount(static_cast<int>(s.markers.size()));
  for (std::size_t i = 0; i < s.markers.size(); ++i) {
    const auto& m = s.markers[i];
    const int r = static_cast<int>(i);
    markers_->setItem(r, 0, new QTableWidgetItem(QString::number(m.frame)));
    markers_->setItem(r, 1, new QTableWidgetItem(QString::fromStdString(m.tumour)));
    markers_->setItem(r, 2, new QTableWidgetItem(m.ring_distance_mm >= 0 ? QString::number(m.ring_distance_mm, 'f', 1) : "—"));
  }
  timeline_->SetSession(s.frames.front().frame, s.frames.back().frame, ticks);
  row_ = 0;
  Render();
  return "";
}

void ReplayPage::ShowRow(int row) {
  if (!player_) return;
  row_ = std::clamp(row, 0, rows() - 1);
  Render();
}

void ReplayPage::Render() {
  if (!player_) return;
  try {
    const cv::Mat frame = player_->Render(static_cast<std::size_t>(row_), visualisation_, layers_);
    if (!frame.empty()) view_->SetFrame(ToQImage(frame));
  } catch (const base::Error& e) {
    info_->setText(QString("Cannot render: ") + e.what());
    Pause();
    return;
  }
  const auto& f = player_->session().frames[row_];
  timeline_->SetPosition(f.frame);
  frame_label_->setText(QString("frame %1 (%2 of %3) · %4 · t %5 s")
                            .arg(f.frame)
                            .arg(row_ + 1)
                            .arg(rows())
                            .arg(QString::fromStdString(track::ToString(f.status)))
                            .arg(f.time_s, 0, 'f', 2));
}

void ReplayPage::Play() {
  if (!player_) return;
  if (row_ + 1 >= rows()) ShowRow(0);
  const double fps = player_->session().header.fps > 0 ? player_->session().header.fps : 25.0;
  timer_->start(std::max(1, static_cast<int>(std::lround(1000.0 / (fps * speed_)))));
  play_->setText("❚❚ Pause");
}

void ReplayPage::Pause() {
  timer_->stop();
  if (play_) play_->setText("▶ Play");
}

void ReplayPage::SetSpeed(double factor) {
  speed_ = std::clamp(factor, 0.25, 4.0);
  if (playing()) Play();  // the new interval
}

bool ReplayPage::JumpToEvent(int index) {
  if (!player_ || index < 0 || index >= static_cast<int>(player_->session().events.size())) return false;
  timeline_->on_seek(player_->session().events[index].frame);
  return true;
}

void ReplayPage::SetVisualisation(track::ReplayVisualisation v) {
  visualisation_box_->setCurrentIndex(static_cast<int>(v));
}

std::string ReplayPage::OpenStudy(const fs::path& file) {
  study_->setRowCount(0);
  try {
    const eval::Study study = eval::ReadStudy(file);
    const eval::StudyStatistics s = eval::ComputeStatistics(study);
    auto add = [&](const std::string& who, const std::string& group, const eval::GroupCounts& g) {
      const int r = study_->rowCount();
      study_->insertRow(r);
      const eval::Interval ci = eval::WilsonInterval(g.negative, g.analysed());
      const QStringList cells = {QString::fromStdString(who), QString::fromStdString(group), QString::number(g.analysed()),
                                 QString::number(g.negative), QString::number(g.contact), QString::number(g.miss),
                                 QString::number(g.excluded),
                                 g.analysed() > 0 ? QString("%1 %").arg(100.0 * g.negative_rate(), 0, 'f', 1) : "—",
                                 QString("%1–%2 %").arg(100.0 * ci.lo, 0, 'f', 1).arg(100.0 * ci.hi, 0, 'f', 1)};
      for (int c = 0; c < cells.size(); ++c) study_->setItem(r, c, new QTableWidgetItem(cells[c]));
    };
    for (const auto& [name, g] : s.groups) add("all", name, g);
    for (const auto& [who, groups] : s.participants)
      for (const auto& [name, g] : groups) add(who, name, g);
    QString text = QString("%1: %2 tumours.").arg(QString::fromStdString(study.file.string())).arg(study.entries.size());
    for (const auto& c : s.comparisons) {
      text += QString(" %1 vs %2: two-tailed Fisher's exact p = %3.")
                  .arg(QString::fromStdString(c.a), QString::fromStdString(c.b))
                  .arg(c.fisher_p, 0, 'f', 4);
    }
    if (!s.excluded.empty()) text += QString(" %1 excluded.").arg(s.excluded.size());
    study_info_->setText(text);
    return "";
  } catch (const base::Error& e) {
    study_info_->setText(QString("The study does not read: ") + e.what());
    return e.what();
  }
}

}  // namespace resectar::ui
