#include "ui/annotate_editor.h"

#include <algorithm>
#include <cmath>

#include <QButtonGroup>
#include <QComboBox>
#include <QRegularExpression>
#include <QTabWidget>
#include <QDoubleSpinBox>
#include <QHBoxLayout>
#include <QHeaderView>
#include <QKeyEvent>
#include <QLabel>
#include <QListWidget>
#include <QMouseEvent>
#include <QPainter>
#include <QPainterPath>
#include <QPushButton>
#include <QSplitter>
#include <QTableWidget>
#include <QTemporaryDir>
#include <QToolButton>
#include <QTouchEvent>
#include <QVBoxLayout>
#include <QWheelEvent>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/io/case_manifest.h"
#include "core/io/ports.h"
#include "core/io/point_cloud.h"
#include "core/pipeline/ports_stage.h"
#include "core/pipeline/stages.h"
#include "core/recon/crop.h"
#include "core/recon/reconstruct.h"
#include "core/reg/contours.h"
#include "ui/view3d.h"

namespace resectar::ui {

bool AnnotationDoc::operator==(const AnnotationDoc& o) const {
  auto same_line = [](const io::Polyline2d& a, const io::Polyline2d& b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
      if (a[i] != b[i]) return false;
    return true;
  };
  if (init_frame != o.init_frame || pairs.size() != o.pairs.size() || strokes.size() != o.strokes.size() ||
      lassos.size() != o.lassos.size() || pending.has_value() != o.pending.has_value() || shafts.size() != o.shafts.size()) {
    return false;
  }
  for (std::size_t i = 0; i < shafts.size(); ++i) {
    if (shafts[i].port != o.shafts[i].port || shafts[i].frame != o.shafts[i].frame || shafts[i].edges != o.shafts[i].edges) return false;
  }
  for (std::size_t i = 0; i < pairs.size(); ++i)
    if (pairs[i].pixel != o.pairs[i].pixel || pairs[i].model_mm != o.pairs[i].model_mm) return false;
  for (const auto& [f, list] : strokes) {
    const auto it = o.strokes.find(f);
    if (it == o.strokes.end() || it->second.size() != list.size()) return false;
    for (std::size_t i = 0; i < list.size(); ++i)
      if (!same_line(list[i].rough, it->second[i].rough) || !same_line(list[i].snapped, it->second[i].snapped)) return false;
  }
  for (const auto& [f, l] : lassos) {
    const auto it = o.lassos.find(f);
    if (it == o.lassos.end() || !same_line(l, it->second)) return false;
  }
  return true;
}

// ---------------------------------------------------------------- canvas

AnnotationCanvas::AnnotationCanvas(QWidget* parent) : QWidget(parent) {
  setAttribute(Qt::WA_AcceptTouchEvents);
  setFocusPolicy(Qt::StrongFocus);
  setMouseTracking(false);
  setMinimumSize(320, 200);
}

void AnnotationCanvas::SetKeyframe(int frame, const cv::Mat& bgr) {
  Cancel();
  frame_ = frame;
  bgr_ = bgr;
  cv::Mat rgb;
  if (!bgr.empty()) cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  image_ = rgb.empty() ? QImage() : QImage(rgb.data, rgb.cols, rgb.rows, static_cast<int>(rgb.step), QImage::Format_RGB888).copy();
  zoom_ = 1.0;
  centre_ = Eigen::Vector2d((image_.width() - 1) / 2.0, (image_.height() - 1) / 2.0);
  update();
}

void AnnotationCanvas::SetDoc(AnnotationDoc doc) {
  doc_ = std::move(doc);
  undo_.clear();
  redo_.clear();
  update();
}

void AnnotationCanvas::Checkpoint() {
  undo_.push_back(doc_);
  redo_.clear();
}

void AnnotationCanvas::Undo() {
  if (undo_.empty()) return;
  redo_.push_back(doc_);
  doc_ = undo_.back();
  undo_.pop_back();
  Changed();
}

void AnnotationCanvas::Redo() {
  if (redo_.empty()) return;
  undo_.push_back(doc_);
  doc_ = redo_.back();
  redo_.pop_back();
  Changed();
}

void AnnotationCanvas::Changed() {
  update();
  if (on_changed) on_changed();
}

void AnnotationCanvas::SetView(double zoom, const Eigen::Vector2d& centre) {
  zoom_ = std::clamp(zoom, 0.25, 16.0);
  centre_ = centre;
  update();
}

double AnnotationCanvas::Scale() const {
  if (image_.isNull()) return 1.0;
  return zoom_ * std::min(static_cast<double>(width()) / image_.width(), static_cast<double>(height()) / image_.height());
}

QPointF AnnotationCanvas::WidgetFromImage(const Eigen::Vector2d& p) const {
  const double s = Scale();
  return QPointF(width() / 2.0 + (p.x() - centre_.x()) * s, height() / 2.0 + (p.y() - centre_.y()) * s);
}

Eigen::Vector2d AnnotationCanvas::ImageFromWidget(const QPointF& w) const {
  const double s = Scale();
  return Eigen::Vector2d(centre_.x() + (w.x() - width() / 2.0) / s, centre_.y() + (w.y() - height() / 2.0) / s);
}

bool AnnotationCanvas::LassoIsBad(const io::Polyline2d& lasso) {
  return lasso.size() < 3 || io::PolygonSelfIntersects(lasso);
}

void AnnotationCanvas::paintEvent(QPaintEvent*) {
  QPainter p(this);
  p.fillRect(rect(), QColor(24, 26, 30));
  if (image_.isNull()) {
    p.setPen(Qt::lightGray);
    p.drawText(rect(), Qt::AlignCenter, "No keyframe");
    return;
  }
  p.setRenderHint(QPainter::Antialiasing);
  p.setRenderHint(QPainter::SmoothPixmapTransform);
  // The image: pixel centres at integer coordinates, so the top-left corner is at (−0.5, −0.5).
  const QPointF tl = WidgetFromImage(Eigen::Vector2d(-0.5, -0.5));
  const QPointF br = WidgetFromImage(Eigen::Vector2d(image_.width() - 0.5, image_.height() - 0.5));
  p.drawImage(QRectF(tl, br), image_);
  auto path = [&](const io::Polyline2d& line, bool closed) {
    QPainterPath pp;
    for (std::size_t i = 0; i < line.size(); ++i) {
      const QPointF w = WidgetFromImage(line[i]);
      if (i == 0) pp.moveTo(w); else pp.lineTo(w);
    }
    if (closed && line.size() > 2) pp.closeSubpath();
    return pp;
  };
  const auto it = doc_.strokes.find(frame_);
  if (it != doc_.strokes.end()) {
    for (const auto& s : it->second) {
      p.setPen(QPen(QColor(230, 60, 60), 2));
      p.drawPath(path(s.rough, false));
      p.setPen(QPen(QColor(250, 220, 40), 2));
      p.drawPath(path(s.snapped, false));
    }
  }
  const auto lasso = doc_.lassos.find(frame_);
  if (lasso != doc_.lassos.end()) {
    const bool bad = LassoIsBad(lasso->second);
    p.setPen(QPen(bad ? QColor(255, 60, 60) : QColor(240, 240, 240), 2, bad ? Qt::DashLine : Qt::SolidLine));
    p.drawPath(path(lasso->second, true));
    if (bad) {
      p.drawText(WidgetFromImage(lasso->second.front()) + QPointF(6, -6), "lasso crosses itself: not saved");
    }
  }
  if (doc_.init_frame == frame_) {
    QFont f = p.font();
    f.setBold(true);
    p.setFont(f);
    for (std::size_t i = 0; i < doc_.pairs.size(); ++i) {
      const QPointF w = WidgetFromImage(doc_.pairs[i].pixel);
      p.setPen(QPen(QColor(60, 220, 240), 2));
      p.drawLine(w + QPointF(-7, 0), w + QPointF(7, 0));
      p.drawLine(w + QPointF(0, -7), w + QPointF(0, 7));
      p.drawText(w + QPointF(8, -8), QString::number(i + 1));
    }
  }
  for (const auto& shaft : doc_.shafts) {
    if (shaft.frame != frame_) continue;
    const bool done = shaft.edges.size() == 2;
    p.setPen(QPen(QColor(255, 140, 0), 2, done ? Qt::SolidLine : Qt::DashLine));
    for (const auto& e : shaft.edges) p.drawLine(WidgetFromImage(e[0]), WidgetFromImage(e[1]));
    const auto& e0 = shaft.edges.front();
    p.drawText(WidgetFromImage((e0[0] + e0[1]) / 2) + QPointF(8, -8),
               QString::fromStdString("shaft → " + shaft.port + (done ? "" : ": draw its other edge")));
  }
  if (doc_.pending && doc_.init_frame == frame_) {
    const QPointF w = WidgetFromImage(*doc_.pending);
    p.setPen(QPen(QColor(255, 160, 40), 2));
    p.drawEllipse(w, 7, 7);
    p.drawText(w + QPointF(9, -9), QString::number(doc_.pairs.size() + 1) + ": pick it on the model");
  }
  if (is_drawing_ && !drawing_.empty()) {
    p.setPen(QPen(tool_ == Tool::kLasso ? QColor(240, 240, 240) : tool_ == Tool::kShaft ? QColor(255, 140, 0) : QColor(230, 60, 60), 2));
    p.drawPath(path(drawing_, false));
  }
}

void AnnotationCanvas::Begin(const QPointF& w) {
  if (image_.isNull()) return;
  const Eigen::Vector2d x = ImageFromWidget(w);
  if (tool_ == Tool::kPair) {
    if (doc_.init_frame >= 0 && doc_.init_frame != frame_ && !doc_.pairs.empty()) {
      if (on_changed) on_changed();  // the editor says why nothing happened
      return;
    }
    Checkpoint();
    doc_.init_frame = frame_;
    doc_.pending = x;
    Changed();
    if (on_pair_pixel) on_pair_pixel(x);
    return;
  }
  if (tool_ == Tool::kErase) {
    EraseAt(x);
    return;
  }
  drawing_ = {x};
  if (tool_ == Tool::kShaft) drawing_.push_back(x);  // a straight edge: its two ends
  is_drawing_ = true;
  if (tool_ == Tool::kStroke && !stroke_seconds_.count(frame_)) stroke_seconds_[frame_] = 0.0;
  stroke_start_ = std::chrono::steady_clock::now();
}

void AnnotationCanvas::Extend(const QPointF& w) {
  if (!is_drawing_) return;
  const Eigen::Vector2d x = ImageFromWidget(w);
  if (tool_ == Tool::kShaft) {
    drawing_.back() = x;
    update();
    return;
  }
  if ((x - drawing_.back()).norm() * Scale() < 1.0) return;  // less than a screen pixel
  drawing_.push_back(x);
  update();
}

void AnnotationCanvas::Finish() {
  if (!is_drawing_) return;
  is_drawing_ = false;
  io::Polyline2d line = std::move(drawing_);
  drawing_.clear();
  if (tool_ == Tool::kStroke) {
    if (line.size() >= 2) {
      Checkpoint();
      reg::SnapOptions so;
      so.band_px = band_px_;
      AnnotationDoc::Stroke s;
      s.rough = line;
      s.snapped = bgr_.empty() ? io::Polyline2d() : reg::SnapStroke(bgr_, line, so);
      doc_.strokes[frame_].push_back(std::move(s));
    }
    stroke_seconds_[frame_] += std::chrono::duration<double>(std::chrono::steady_clock::now() - stroke_start_).count();
  } else if (tool_ == Tool::kLasso) {
    if (line.size() >= 3) {
      Checkpoint();
      doc_.lassos[frame_] = line;
    }
  } else if (tool_ == Tool::kShaft) {
    if (line.size() == 2 && (line[1] - line[0]).norm() * Scale() >= 8.0) {  // not a click
      Checkpoint();
      auto open = std::find_if(doc_.shafts.begin(), doc_.shafts.end(), [&](const AnnotationDoc::Shaft& s) {
        return s.frame == frame_ && s.port == shaft_port_ && s.edges.size() == 1;
      });
      if (open == doc_.shafts.end()) {
        doc_.shafts.push_back({shaft_port_, frame_, {}});
        open = doc_.shafts.end() - 1;
      }
      open->edges.push_back({line[0], line[1]});
    }
  }
  Changed();
}

void AnnotationCanvas::Cancel() {
  is_drawing_ = false;
  drawing_.clear();
  panning_ = pinching_ = false;
  update();
}

void AnnotationCanvas::EraseAt(const Eigen::Vector2d& x) {
  const double reach = 12.0 / Scale();  // 12 screen px
  auto near_line = [&](const io::Polyline2d& l) {
    for (std::size_t i = 0; i + 1 < l.size(); ++i) {
      const Eigen::Vector2d a = l[i], d = l[i + 1] - a;
      const double t = d.squaredNorm() > 0 ? std::clamp((x - a).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
      if ((a + t * d - x).norm() <= reach) return true;
    }
    return l.size() == 1 && (l[0] - x).norm() <= reach;
  };
  if (doc_.init_frame == frame_) {
    for (std::size_t i = 0; i < doc_.pairs.size(); ++i) {
      if ((doc_.pairs[i].pixel - x).norm() <= reach) {
        Checkpoint();
        doc_.pairs.erase(doc_.pairs.begin() + static_cast<long>(i));
        Changed();
        return;
      }
    }
  }
  auto it = doc_.strokes.find(frame_);
  if (it != doc_.strokes.end()) {
    for (std::size_t i = 0; i < it->second.size(); ++i) {
      if (near_line(it->second[i].rough) || near_line(it->second[i].snapped)) {
        Checkpoint();
        it->second.erase(it->second.begin() + static_cast<long>(i));
        if (it->second.empty()) doc_.strokes.erase(it);
        Changed();
        return;
      }
    }
  }
  for (std::size_t i = 0; i < doc_.shafts.size(); ++i) {
    if (doc_.shafts[i].frame != frame_) continue;
    for (const auto& e : doc_.shafts[i].edges) {
      if (near_line({e[0], e[1]})) {
        Checkpoint();
        doc_.shafts.erase(doc_.shafts.begin() + static_cast<long>(i));
        Changed();
        return;
      }
    }
  }
  auto lasso = doc_.lassos.find(frame_);
  if (lasso != doc_.lassos.end()) {
    io::Polyline2d closed = lasso->second;
    closed.push_back(closed.front());
    if (near_line(closed)) {
      Checkpoint();
      doc_.lassos.erase(lasso);
      Changed();
    }
  }
}

void AnnotationCanvas::mousePressEvent(QMouseEvent* e) {
  setFocus();
  if (e->button() == Qt::MiddleButton || e->button() == Qt::RightButton) {
    panning_ = true;
    pan_from_ = e->localPos();
  } else if (e->button() == Qt::LeftButton) {
    Begin(e->localPos());
  }
}

void AnnotationCanvas::mouseMoveEvent(QMouseEvent* e) {
  if (panning_) {
    const QPointF d = e->localPos() - pan_from_;
    pan_from_ = e->localPos();
    centre_ -= Eigen::Vector2d(d.x(), d.y()) / Scale();
    update();
  } else {
    Extend(e->localPos());
  }
}

void AnnotationCanvas::mouseReleaseEvent(QMouseEvent* e) {
  if (panning_ && (e->button() == Qt::MiddleButton || e->button() == Qt::RightButton)) {
    panning_ = false;
  } else if (e->button() == Qt::LeftButton) {
    Finish();
  }
}

void AnnotationCanvas::wheelEvent(QWheelEvent* e) {
  // Zoom about the cursor: the image point under it stays there.
  const QPointF at = e->position();
  const Eigen::Vector2d before = ImageFromWidget(at);
  zoom_ = std::clamp(zoom_ * std::pow(1.0015, e->angleDelta().y()), 0.25, 16.0);
  const Eigen::Vector2d after = ImageFromWidget(at);
  centre_ += before - after;
  update();
}

void AnnotationCanvas::keyPressEvent(QKeyEvent* e) {
  if (e->key() == Qt::Key_Escape) {
    if (doc_.pending) {
      Checkpoint();
      doc_.pending.reset();
      Changed();
    }
    Cancel();
  } else if (e->matches(QKeySequence::Undo)) {
    Undo();
  } else if (e->matches(QKeySequence::Redo) ||
             (e->key() == Qt::Key_Z && e->modifiers() == (Qt::ControlModifier | Qt::ShiftModifier))) {
    Redo();
  } else {
    QWidget::keyPressEvent(e);
  }
}

bool AnnotationCanvas::event(QEvent* e) {
  if (e->type() != QEvent::TouchBegin && e->type() != QEvent::TouchUpdate && e->type() != QEvent::TouchEnd &&
      e->type() != QEvent::TouchCancel) {
    return QWidget::event(e);
  }
  auto* t = static_cast<QTouchEvent*>(e);
  const auto& points = t->touchPoints();
  if (e->type() == QEvent::TouchCancel) {
    Cancel();
  } else if (points.size() >= 2) {
    // Two fingers: pan and pinch-zoom (a stroke begun by the first finger is dropped).
    if (is_drawing_) Cancel();
    const QPointF a = points[0].pos(), b = points[1].pos(), mid = (a + b) / 2;
    const double dist = std::max(1.0, std::hypot(a.x() - b.x(), a.y() - b.y()));
    if (!pinching_) {
      pinching_ = true;
      pinch_distance_ = dist;
      pinch_zoom_ = zoom_;
      pinch_centre_ = ImageFromWidget(mid);  // the image point under the fingers stays under them
    } else {
      zoom_ = std::clamp(pinch_zoom_ * dist / pinch_distance_, 0.25, 16.0);
      centre_ = pinch_centre_ - Eigen::Vector2d(mid.x() - width() / 2.0, mid.y() - height() / 2.0) / Scale();
      update();
    }
    if (e->type() == QEvent::TouchEnd) pinching_ = false;
  } else if (points.size() == 1 && !pinching_) {
    const QTouchEvent::TouchPoint& p = points[0];
    if (p.state() == Qt::TouchPointPressed) Begin(p.pos());
    else if (p.state() == Qt::TouchPointMoved) Extend(p.pos());
    else if (p.state() == Qt::TouchPointReleased) Finish();
  } else if (e->type() == QEvent::TouchEnd) {
    pinching_ = false;
  }
  e->accept();
  return true;
}

// ---------------------------------------------------------------- editor

AnnotateEditor::AnnotateEditor(QWidget* parent) : QWidget(parent) {
  auto* layout = new QHBoxLayout(this);
  auto* left = new QVBoxLayout;
  list_ = new QListWidget;
  list_->setObjectName("draw-keyframes");
  list_->setMaximumWidth(190);
  left->addWidget(new QLabel("Keyframes (✎ annotated)"));
  left->addWidget(list_, 1);
  auto* tools = new QButtonGroup(this);
  const std::pair<const char*, AnnotationCanvas::Tool> kinds[] = {{"Stroke", AnnotationCanvas::Tool::kStroke},
                                                                   {"Lasso", AnnotationCanvas::Tool::kLasso},
                                                                   {"Pair", AnnotationCanvas::Tool::kPair},
                                                                   {"Shaft", AnnotationCanvas::Tool::kShaft},
                                                                   {"Erase", AnnotationCanvas::Tool::kErase}};
  auto* tool_row = new QHBoxLayout;
  canvas_ = new AnnotationCanvas;
  canvas_->setObjectName("annotation-canvas");
  for (const auto& [name, tool] : kinds) {
    auto* b = new QToolButton;
    b->setText(name);
    b->setObjectName(QString("tool-") + QString(name).toLower());
    b->setCheckable(true);
    b->setChecked(tool == AnnotationCanvas::Tool::kStroke);
    tools->addButton(b);
    tool_row->addWidget(b);
    const AnnotationCanvas::Tool t = tool;
    connect(b, &QToolButton::toggled, this, [this, t](bool on) {
      if (on) canvas_->SetTool(t);
    });
  }
  left->addLayout(tool_row);
  auto* band_row = new QHBoxLayout;
  band_row->addWidget(new QLabel("Snap band"));
  band_ = new QDoubleSpinBox;
  band_->setRange(2, 40);
  band_->setValue(8);
  band_->setSuffix(" px");
  band_row->addWidget(band_);
  left->addLayout(band_row);
  connect(band_, QOverload<double>::of(&QDoubleSpinBox::valueChanged), this, [this](double v) { canvas_->SetBand(v); });
  auto* port_row = new QHBoxLayout;
  port_row->addWidget(new QLabel("Shafts of port"));
  shaft_port_ = new QComboBox;
  shaft_port_->setObjectName("shaft-port");
  shaft_port_->setEditable(true);  // a new port is typed in
  shaft_port_->setToolTip("The port the Shaft tool marks: each shaft view is its two edges in one keyframe; a port needs "
                          "three or more views of two or more tool positions");
  port_row->addWidget(shaft_port_, 1);
  left->addLayout(port_row);
  connect(shaft_port_, &QComboBox::currentTextChanged, this,
          [this](const QString& t) { canvas_->SetShaftPort(t.trimmed().isEmpty() ? "port" : t.trimmed().toStdString()); });
  auto* estimate = new QPushButton("Estimate ports from shafts");
  estimate->setObjectName("estimate-ports");
  left->addWidget(estimate);
  connect(estimate, &QPushButton::clicked, this, [this] { EstimatePorts(); });
  auto* undo = new QPushButton("Undo");
  auto* redo = new QPushButton("Redo");
  auto* save = new QPushButton("Save annotations");
  save->setObjectName("save-annotations");
  auto* edit_row = new QHBoxLayout;
  edit_row->addWidget(undo);
  edit_row->addWidget(redo);
  left->addLayout(edit_row);
  left->addWidget(save);
  pairs_ = new QTableWidget(0, 3);
  pairs_->setObjectName("init-pairs");
  pairs_->setHorizontalHeaderLabels({"#", "pixel", "PnP px"});
  pairs_->horizontalHeader()->setStretchLastSection(true);
  pairs_->verticalHeader()->hide();
  pairs_->setColumnWidth(0, 24);
  pairs_->setColumnWidth(1, 96);
  pairs_->setMaximumWidth(190);
  left->addWidget(pairs_, 1);
  pairs_error_ = new QLabel;
  pairs_error_->setObjectName("pairs-error");
  pairs_error_->setWordWrap(true);
  pairs_error_->setMaximumWidth(190);
  pairs_error_->setStyleSheet("color: #e74c3c;");
  pairs_error_->hide();
  left->addWidget(pairs_error_);
  status_ = new QLabel;
  status_->setObjectName("annotate-status");
  status_->setWordWrap(true);
  status_->setMaximumWidth(190);
  left->addWidget(status_);
  layout->addLayout(left);
  auto* split = new QSplitter;
  split->addWidget(canvas_);
  model_ = new View3D;
  model_->setObjectName("pick-model");
  cloud_view_ = new View3D;
  cloud_view_->setObjectName("crop-preview");
  right_ = new QTabWidget;
  right_->setObjectName("draw-3d");
  right_->addTab(model_, "Model");
  right_->setTabToolTip(0, "The pre-operative organ: click the point of the pending pair");
  right_->addTab(cloud_view_, "Crop");
  split->addWidget(right_);
  split->setStretchFactor(0, 3);
  split->setStretchFactor(1, 2);
  split->setSizes({600, 400});
  right_->setMinimumWidth(200);
  layout->addWidget(split, 1);

  connect(undo, &QPushButton::clicked, this, [this] { canvas_->Undo(); });
  connect(redo, &QPushButton::clicked, this, [this] { canvas_->Redo(); });
  connect(save, &QPushButton::clicked, this, [this] { Save(); });
  connect(list_, &QListWidget::currentRowChanged, this, [this](int row) {
    if (row < 0) return;
    ShowKeyframe(list_->item(row)->data(Qt::UserRole).toInt());
  });
  canvas_->on_changed = [this] { Refresh(); };
  canvas_->on_pair_pixel = [this](const Eigen::Vector2d&) {
    status_->setText("Now click the same point on the model (right).");
  };
  model_->on_click = [this](const QPoint& at) {
    if (!canvas_->doc().pending) return;
    if (const auto p = model_->PickSurface(at)) PickModelPoint(*p);
  };
}

void AnnotateEditor::Load(const fs::path& case_dir) {
  case_dir_ = case_dir;
  images_.clear();
  list_->clear();
  status_->clear();
  AnnotationDoc doc;
  shafts_read_ = false;
  item_errors_.clear();
  pairs_error_->hide();
  previewed_lassos_.clear();
  cropped_points_ = -1;
  preview_valid_ = false;
  dense_.reset();
  cloud_view_->Clear();
  const io::CaseManifest m = io::LoadCase(case_dir);
  const std::vector<recon::KeyframeRecord> keyframes = recon::ReadKeyframes(case_dir);
  K_ = recon::ReadKeyframeCamera(case_dir, Eigen::Matrix3d::Identity()).K;
  for (const auto& k : keyframes) images_[k.frame] = case_dir / k.image;
  const io::AnnotationContext ctx = io::CaseAnnotationContext(case_dir);
  width_ = ctx.width;
  height_ = ctx.height;
  const fs::path ann = case_dir / "annotations";
  try {
    if (fs::exists(ann / "contours.json")) {
      for (const auto& k : io::ReadContours(ann / "contours.json", ctx).keyframes) {
        for (std::size_t i = 0; i < k.strokes.size(); ++i) {
          doc.strokes[k.frame].push_back({k.strokes[i], i < k.fragments.size() ? k.fragments[i] : io::Polyline2d()});
        }
      }
    }
    if (fs::exists(ann / "init.json")) {
      const io::InitAnnotations init = io::ReadInit(ann / "init.json", ctx);
      doc.init_frame = init.frame;
      doc.pairs = init.pairs;
    }
    if (fs::exists(ann / "crop.json")) {
      for (const auto& l : io::ReadCrop(ann / "crop.json", ctx).lassos) doc.lassos[l.frame] = l.polygon;
    }
  } catch (const base::Error& e) {
    status_->setText(QString("The case's annotations do not read (starting empty): ") + e.what());
    doc = AnnotationDoc();
  }
  try {
    if (fs::exists(ann / "shafts.json")) {
      for (const auto& mp : pipeline::ReadShafts(ann / "shafts.json", ctx.width, ctx.height)) {
        for (const auto& mark : mp.marks) doc.shafts.push_back({mp.name, mark.frame, {mark.edge_a, mark.edge_b}});
      }
    }
    shafts_read_ = true;
  } catch (const base::Error& e) {
    doc.shafts.clear();
    status_->setText(status_->text() + (status_->text().isEmpty() ? "" : "\n") +
                     QString("The shafts do not read (kept as shafts.unreadable.json on the next save): ") + e.what());
  }
  canvas_->SetDoc(doc);
  // The model to pick on: the pre-operative organ surface (its frame is the pairs' model frame).
  model_->Clear();
  const fs::path organ = !m.organ.empty() ? case_dir / m.organ : case_dir / "model" / "organ.vtp";
  try {
    model_->AddSurface(organ, QColor(200, 90, 80));
    model_->ResetCamera();
  } catch (const base::Error& e) {
    status_->setText(QString("No model to pick on: ") + e.what());
  }
  for (const auto& k : keyframes) {
    auto* item = new QListWidgetItem(list_);
    item->setData(Qt::UserRole, k.frame);
  }
  Refresh();
  // The reference keyframe first (ports.json's frame: where the pairs and the lasso belong).
  int first = keyframes.empty() ? -1 : keyframes.front().frame;
  QStringList port_names;
  try {
    if (!m.ports.empty() && fs::exists(case_dir / m.ports)) {
      const io::PortsFile ports = io::ReadPorts(case_dir / m.ports);
      first = ports.frame;
      for (const auto& p : ports.ports) port_names << QString::fromStdString(p.name);
    }
  } catch (const base::Error&) {
  }
  for (const auto& s : doc.shafts) {
    if (!port_names.contains(QString::fromStdString(s.port))) port_names << QString::fromStdString(s.port);
  }
  if (port_names.isEmpty()) port_names << "left" << "right";
  shaft_port_->clear();
  shaft_port_->addItems(port_names);
  ShowKeyframe(first);
}

bool AnnotateEditor::ShowKeyframe(int frame) {
  const auto it = images_.find(frame);
  if (it == images_.end()) return false;
  canvas_->SetKeyframe(frame, cv::imread(it->second.string(), cv::IMREAD_COLOR));
  for (int r = 0; r < list_->count(); ++r) {
    if (list_->item(r)->data(Qt::UserRole).toInt() == frame && list_->currentRow() != r) {
      const QSignalBlocker block(list_);
      list_->setCurrentRow(r);
    }
  }
  return true;
}

void AnnotateEditor::PickModelPoint(const Eigen::Vector3d& model_mm) {
  AnnotationDoc& d = canvas_->doc();
  if (!d.pending) return;
  canvas_->Checkpoint();
  io::InitPair p;
  p.pixel = *d.pending;
  p.model_mm = model_mm;
  p.label = "pair " + std::to_string(d.pairs.size() + 1);
  d.pairs.push_back(p);
  d.pending.reset();
  canvas_->update();
  Refresh();
}

void AnnotateEditor::UpdatePairs() {
  const AnnotationDoc& d = canvas_->doc();
  residuals_.clear();
  if (d.pairs.size() >= 4) {
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    for (const auto& p : d.pairs) {
      object.emplace_back(p.model_mm.x(), p.model_mm.y(), p.model_mm.z());
      image.emplace_back(p.pixel.x(), p.pixel.y());
    }
    cv::Mat K(3, 3, CV_64F), rvec, tvec;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) K.at<double>(a, b) = K_(a, b);
    bool ok = false;
    try {
      ok = cv::solvePnP(object, image, K, cv::noArray(), rvec, tvec, false,
                        d.pairs.size() >= 6 ? cv::SOLVEPNP_ITERATIVE : cv::SOLVEPNP_EPNP);
    } catch (const cv::Exception&) {
      ok = false;
    }
    if (ok) {
      std::vector<cv::Point2d> proj;
      cv::projectPoints(object, rvec, tvec, K, cv::noArray(), proj);
      for (std::size_t i = 0; i < proj.size(); ++i) residuals_.push_back(cv::norm(proj[i] - image[i]));
    }
  }
  pairs_->setRowCount(static_cast<int>(d.pairs.size()));
  for (std::size_t i = 0; i < d.pairs.size(); ++i) {
    const int r = static_cast<int>(i);
    pairs_->setItem(r, 0, new QTableWidgetItem(QString::number(i + 1)));
    pairs_->setItem(r, 1, new QTableWidgetItem(QString("%1, %2").arg(d.pairs[i].pixel.x(), 0, 'f', 1).arg(d.pairs[i].pixel.y(), 0, 'f', 1)));
    pairs_->setItem(r, 2, new QTableWidgetItem(i < residuals_.size() ? QString::number(residuals_[i], 'f', 1) : QString("–")));
  }
  model_->ClearMarkers();
  const double radius = std::max(0.8, 0.012 * model_->SceneDiagonal());
  for (std::size_t i = 0; i < d.pairs.size(); ++i) {
    model_->AddMarker(d.pairs[i].model_mm, radius, QColor(60, 220, 240), std::to_string(i + 1));
  }
  model_->Render();
}

void AnnotateEditor::Refresh() {
  const AnnotationDoc& d = canvas_->doc();
  for (int r = 0; r < list_->count(); ++r) {
    const int f = list_->item(r)->data(Qt::UserRole).toInt();
    QStringList what;
    const auto s = d.strokes.find(f);
    if (s != d.strokes.end()) what << QString("%1 stroke%2").arg(s->second.size()).arg(s->second.size() == 1 ? "" : "s");
    if (d.init_frame == f && !d.pairs.empty()) what << QString("%1 pairs").arg(d.pairs.size());
    if (d.lassos.count(f)) what << "lasso";
    const auto shafts = std::count_if(d.shafts.begin(), d.shafts.end(), [f](const AnnotationDoc::Shaft& s) { return s.frame == f; });
    if (shafts > 0) what << QString("%1 shaft%2").arg(shafts).arg(shafts == 1 ? "" : "s");
    const auto error = item_errors_.find("keyframe " + std::to_string(f));
    list_->item(r)->setForeground(error != item_errors_.end() ? QColor(231, 76, 60) : palette().color(QPalette::Text));
    list_->item(r)->setToolTip(error != item_errors_.end() ? error->second : QString());
    list_->item(r)->setText(QString("%1frame %2%3").arg(what.isEmpty() ? "" : "✎ ").arg(f).arg(what.isEmpty() ? "" : "\n  " + what.join(", ")));
  }
  if (canvas_->tool() == AnnotationCanvas::Tool::kPair && d.init_frame >= 0 && d.init_frame != canvas_->frame() && !d.pairs.empty()) {
    status_->setText(QString("The pairs belong to keyframe %1: draw them there (or erase them first).").arg(d.init_frame));
  }
  UpdatePairs();
  UpdateCropPreview();
}

void AnnotateEditor::UpdateCropPreview() {
  const AnnotationDoc& d = canvas_->doc();
  if (preview_valid_ && d.lassos == previewed_lassos_) return;  // unchanged
  previewed_lassos_ = d.lassos;
  preview_valid_ = true;
  // The tab's title stays short (the splitter is narrow); the figures are its tooltip.
  auto crop_tab = [this](const QString& text) {
    right_->setTabToolTip(1, text);
    right_->setTabText(1, cropped_points_ >= 0 ? QString("Crop (%1)").arg(cropped_points_) : QString("Crop"));
  };
  cropped_points_ = -1;
  cloud_view_->Clear();
  const fs::path dense = case_dir_ / "cloud" / "dense.ply";
  if (case_dir_.empty() || !fs::exists(dense)) {
    crop_tab("Cropped cloud: no dense cloud yet (run Reconstruct)");
    cloud_view_->Render();
    return;
  }
  try {
    // The lassos that can be applied: closed, not crossing themselves, on posed keyframes.
    std::map<int, Eigen::Isometry3d> poses;
    for (const auto& k : recon::ReadKeyframes(case_dir_)) poses[k.frame] = k.camera_from_world;
    io::CropAnnotations crop;
    std::vector<recon::CropView> views;
    for (const auto& [f, l] : d.lassos) {
      if (AnnotationCanvas::LassoIsBad(l) || !poses.count(f)) continue;
      crop.lassos.push_back({f, l});
      views.push_back({f, K_, width_, height_, poses.at(f)});
    }
    if (!dense_) dense_ = std::make_shared<const io::PointCloud>(io::ReadPointCloud(dense));
    const io::PointCloud& all = *dense_;
    if (crop.lassos.empty()) {
      cloud_view_->AddPointCloud(all, QColor(150, 150, 150), 1.5);
      crop_tab(QString(d.lassos.empty() ? "Cropped cloud: no lasso, all %1 points"
                                        : "Cropped cloud: no lasso that can be applied, all %1 points").arg(all.size()));
    } else {
      const io::PointCloud kept = recon::CropCloud(all, crop, views);
      cropped_points_ = kept.size();
      // The discarded points dim and small, the kept ones in their colours.
      std::vector<Eigen::Vector3d> grey;
      grey.reserve(static_cast<std::size_t>(all.size()));
      for (int i = 0; i < all.size(); ++i) grey.emplace_back(all.points.row(i).transpose());
      cloud_view_->AddPoints(grey, QColor(70, 70, 78), 1.0);
      if (kept.size() > 0) cloud_view_->AddPointCloud(kept, QColor(240, 200, 60), 3.0);
      crop_tab(QString("Cropped cloud: %1 of %2 points kept").arg(kept.size()).arg(all.size()));
    }
    cloud_view_->ResetCamera();
    // An overview of the whole cloud (kept and dropped), not the keyframe's view: through the
    // keyframe's camera a narrow panel shows only a magnified middle of the crop.
  } catch (const base::Error& e) {
    crop_tab(QString("Cropped cloud: cannot preview: ") + e.what());
  }
  cloud_view_->Render();
}

QString AnnotateEditor::ItemError(const std::string& item) const {
  const auto it = item_errors_.find(item);
  return it == item_errors_.end() ? QString() : it->second;
}

// A failed save's message, put beside the item it names: the annotation file tells which kind,
// "frame N" / "keyframe N" which keyframe.
void AnnotateEditor::ShowItemErrors(const std::string& message) {
  item_errors_.clear();
  const QString text = QString::fromStdString(message);
  if (!message.empty()) {
    if (message.find("init.json") != std::string::npos) item_errors_["pairs"] = text;
    if (message.find("crop.json") != std::string::npos) item_errors_["lasso"] = text;
    const QRegularExpression frame_re("\\b(?:key)?frame (\\d+)");
    for (auto m = frame_re.globalMatch(text); m.hasNext();) item_errors_["keyframe " + m.next().captured(1).toStdString()] = text;
    // contours.json's fields name the entry (keyframes[i]): the i-th keyframe saved.
    if (message.find("contours.json") != std::string::npos) {
      const QRegularExpression entry_re("keyframes\\[(\\d+)\\]");
      for (auto m = entry_re.globalMatch(text); m.hasNext();) {
        const int i = m.next().captured(1).toInt();
        if (i >= 0 && i < static_cast<int>(saved_contour_frames_.size())) {
          item_errors_["keyframe " + std::to_string(saved_contour_frames_[static_cast<std::size_t>(i)])] = text;
        }
      }
    }
    if (item_errors_.empty()) item_errors_["contours"] = text;
  }
  pairs_error_->setText(ItemError("pairs"));
  pairs_error_->setVisible(!ItemError("pairs").isEmpty());
  Refresh();
}

void AnnotateEditor::SaveShafts() {
  const AnnotationDoc& d = canvas_->doc();
  std::vector<pipeline::MarkedPort> ports;
  for (const auto& s : d.shafts) {
    if (s.edges.size() != 2) continue;
    auto it = std::find_if(ports.begin(), ports.end(), [&](const pipeline::MarkedPort& p) { return p.name == s.port; });
    if (it == ports.end()) {
      ports.push_back({s.port, {}});
      it = ports.end() - 1;
    }
    it->marks.push_back({s.frame, s.edges[0], s.edges[1]});
  }
  const fs::path file = case_dir_ / "annotations" / "shafts.json";
  std::error_code ec;
  if (!shafts_read_ && fs::exists(file, ec)) {
    // The case's shafts.json did not read when the case was loaded: kept aside, never lost.
    fs::rename(file, case_dir_ / "annotations" / "shafts.unreadable.json", ec);
    if (ec) throw base::IoError(file.string(), "did not read and cannot be kept aside: " + ec.message());
    shafts_read_ = true;
  }
  if (ports.empty()) {
    fs::remove(file, ec);  // every shaft erased (the file read, so they were the operator's to erase)
    return;
  }
  fs::create_directories(file.parent_path());
  pipeline::WriteShafts(file, ports);
}

std::string AnnotateEditor::EstimatePorts() {
  const AnnotationDoc& d = canvas_->doc();
  std::string why;
  std::vector<std::string> notes;
  for (const auto& s : d.shafts) {
    if (s.edges.size() != 2) notes.push_back("the shaft of \"" + s.port + "\" on keyframe " + std::to_string(s.frame) + " has one edge: not used");
  }
  try {
    SaveShafts();
  } catch (const base::Error& e) {
    why = e.what();
  }
  if (why.empty() && !fs::exists(case_dir_ / "annotations" / "shafts.json")) why = "no complete shaft: draw both edges of each";
  if (why.empty()) {
    pipeline::PortsOptions o;
    o.shafts = (case_dir_ / "annotations" / "shafts.json").string();
    o.force = true;
    // The ports stay in the reference keyframe's frame when the case has one.
    try {
      const io::CaseManifest m = io::LoadCase(case_dir_);
      if (!m.ports.empty() && fs::exists(case_dir_ / m.ports)) o.frame = io::ReadPorts(case_dir_ / m.ports).frame;
    } catch (const base::Error&) {
    }
    const pipeline::StageResult r = pipeline::RunPorts(case_dir_, o);
    if (!r.ok()) {
      why = r.message;
    } else {
      QString text = "Ports estimated and written to ports.json (the old one kept as ports.previous.json):";
      for (const auto& line : r.summary) text += "\n" + QString::fromStdString(line);
      for (const auto& n : notes) text += "\n" + QString::fromStdString(n);
      status_->setText(text);
      return "";
    }
  }
  status_->setText(QString::fromStdString("Ports not estimated: " + why));
  return why;
}

std::string AnnotateEditor::Save() {
  const AnnotationDoc& d = canvas_->doc();
  QTemporaryDir tmp;
  if (!tmp.isValid()) {
    status_->setText("Cannot create a temporary folder to save through");
    return "no temporary folder";
  }
  const fs::path dir = tmp.path().toStdString();
  pipeline::AnnotateOptions o;
  o.force = true;
  std::vector<std::string> skipped;
  saved_contour_frames_.clear();
  if (!d.strokes.empty()) {
    io::ContourAnnotations c;
    for (const auto& [f, list] : d.strokes) {
      io::ContourKeyframe k;
      k.frame = f;
      saved_contour_frames_.push_back(f);
      for (const auto& s : list) {
        k.strokes.push_back(s.rough);
        k.fragments.push_back(s.snapped);
      }
      c.keyframes.push_back(k);
    }
    io::WriteAnnotation(dir / "contours.json", io::ToJson(c));
    o.contours = (dir / "contours.json").string();
  }
  if (!d.pairs.empty()) {
    io::InitAnnotations init;
    init.frame = d.init_frame;
    init.pairs = d.pairs;
    io::WriteAnnotation(dir / "init.json", io::ToJson(init));
    o.init = (dir / "init.json").string();
  }
  io::CropAnnotations crop;
  for (const auto& [f, l] : d.lassos) {
    if (AnnotationCanvas::LassoIsBad(l)) {
      skipped.push_back("the lasso of keyframe " + std::to_string(f) + " crosses itself and was not saved");
      continue;
    }
    crop.lassos.push_back({f, l});
  }
  if (!crop.lassos.empty()) {
    io::WriteAnnotation(dir / "crop.json", io::ToJson(crop));
    o.crop = (dir / "crop.json").string();
  }
  try {
    SaveShafts();
  } catch (const base::Error& e) {
    skipped.push_back(std::string("the shafts were not saved: ") + e.what());
  }
  if (o.contours.empty() && o.init.empty() && o.crop.empty()) {
    const std::string why = skipped.empty() ? (d.shafts.empty() ? "nothing to save" : "") : skipped.front();
    status_->setText(QString::fromStdString(why.empty() ? "Shafts saved to annotations/shafts.json." : why));
    return why;
  }
  const pipeline::StageResult r = pipeline::RunAnnotate(case_dir_, o);
  ShowItemErrors(r.ok() ? "" : r.message);
  std::string why = r.ok() ? "" : r.message;
  if (why.empty() && !skipped.empty()) why = skipped.front();
  QString text = r.ok() ? "Saved to annotations/." : QString::fromStdString("Not saved: " + r.message);
  for (const auto& s : skipped) text += QString::fromStdString("\n" + s);
  status_->setText(text);
  return why;
}

}  // namespace resectar::ui
