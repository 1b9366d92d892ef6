// The Reconstruct step's views (step_views.h): the exploration video with a scrubber, the
// keyframe strip and the dense cloud with the keyframe cameras. Also the Annotate step's
// read-only view of the annotations.
#include <QHBoxLayout>
#include <QLabel>
#include <QListWidget>
#include <QPainter>
#include <QSlider>
#include <QVBoxLayout>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/annotations.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"
#include "core/recon/keyframes.h"
#include "core/recon/reconstruct.h"
#include "ui/background.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "ui/annotate_editor.h"
#include "ui/step_views.h"
#include "ui/view3d.h"

namespace resectar::ui {

namespace {

using nlohmann::json;

// The exploration video, one frame at a time under a scrubber.
class VideoPreview : public QWidget {
 public:
  VideoPreview() {
    setObjectName("video-preview");
    auto* layout = new QVBoxLayout(this);
    view_ = new FrameView;
    layout->addWidget(view_, 1);
    auto* row = new QHBoxLayout;
    slider_ = new QSlider(Qt::Horizontal);
    slider_->setObjectName("scrubber");
    slider_->setTracking(false);  // decode on release (and on each arrow/page step), not on every pixel of a drag
    label_ = new QLabel;
    label_->setMinimumWidth(220);
    row->addWidget(slider_, 1);
    row->addWidget(label_);
    layout->addLayout(row);
    connect(slider_, &QSlider::valueChanged, this, [this](int f) { Show(f); });
    connect(slider_, &QSlider::sliderMoved, this,
            [this](int f) { label_->setText(QString("frame %1 / %2").arg(f).arg(slider_->maximum())); });
  }
  void Load(const fs::path& case_dir) {
    reader_.reset();
    try {
      const io::CaseManifest m = io::LoadCase(case_dir);
      if (m.exploration_video.empty()) throw base::InputError((case_dir / "case.json").string() + ": names no exploration video");
      reader_ = std::make_unique<io::VideoReader>(io::VideoReader::OpenFile(case_dir / m.exploration_video));
      const int n = static_cast<int>(std::max<std::int64_t>(1, reader_->info().frame_count));
      slider_->setEnabled(true);
      slider_->blockSignals(true);
      slider_->setRange(0, n - 1);
      slider_->setValue(0);
      slider_->blockSignals(false);
      Show(0);
    } catch (const std::exception& e) {
      slider_->setEnabled(false);
      view_->SetFrame(QImage());
      label_->setText(QString("No video: ") + e.what());
    }
  }
  // Shows frame f (the strip's click calls it too).
  void Show(int f) {
    if (!reader_) return;
    if (slider_->value() != f) {
      slider_->setValue(f);  // calls back here
      return;
    }
    cv::Mat frame;
    try {
      if (reader_->position() != f) reader_->Seek(f);
      if (!reader_->Read(&frame)) throw base::FormatError("video", "cannot decode frame " + std::to_string(f));
    } catch (const std::exception& e) {
      label_->setText(e.what());
      return;
    }
    view_->SetFrame(ToQImage(frame));
    const double fps = reader_->info().fps;
    label_->setText(QString("frame %1 / %2  (%3 s)").arg(f).arg(slider_->maximum()).arg(fps > 0 ? f / fps : 0.0, 0, 'f', 2));
  }

 private:
  std::unique_ptr<io::VideoReader> reader_;
  FrameView* view_;
  QSlider* slider_;
  QLabel* label_;
};

// One thumbnail of the strip: the keyframe with a green (posed by SfM) or red (not) border.
QImage Thumbnail(const fs::path& image, bool posed) {
  cv::Mat bgr = cv::imread(image.string(), cv::IMREAD_COLOR);
  QImage img = bgr.empty() ? QImage(160, 90, QImage::Format_RGB32) : ToQImage(bgr).scaledToWidth(160, Qt::SmoothTransformation);
  if (bgr.empty()) img.fill(QColor(40, 40, 40));
  QPainter p(&img);
  p.setPen(QPen(posed ? QColor(46, 204, 113) : QColor(231, 76, 60), 6));
  p.drawRect(img.rect());
  return img;
}

// The keyframe strip: frame, score, posed or not; the thumbnails are decoded on a worker.
class KeyframeStrip : public QListWidget {
 public:
  KeyframeStrip() {
    setObjectName("keyframe-strip");
    setViewMode(QListView::IconMode);
    setIconSize(QSize(160, 90));
    setResizeMode(QListView::Adjust);
    setMovement(QListView::Static);
    setSpacing(6);
  }
  void Load(QLabel* caption, const fs::path& case_dir) {
    clear();
    const fs::path file = case_dir / "keyframes" / "keyframes.json";
    json j;
    try {
      j = json::parse(base::ReadFileBytes(file));
    } catch (const std::exception& e) {
      caption->setText(QString("No keyframes yet: ") + e.what());
      loads_.Next();  // drops a load under way
      return;
    }
    struct Item {
      int frame;
      double score;
      bool posed;
      std::string image;
      bool operator<(const Item& o) const { return frame < o.frame; }
    };
    std::vector<Item> items;
    for (const auto& k : j.value("keyframes", json::array()))
      items.push_back({k.value("frame", -1), k.value("score", 0.0), true, k.value("image", std::string())});
    for (const auto& u : j.value("unposed", json::array())) {
      const int frame = u.is_number() ? u.get<int>() : u.value("frame", -1);
      items.push_back({frame, -1.0, false, "keyframes/images/" + recon::KeyframeImageName(frame)});
    }
    std::sort(items.begin(), items.end());
    int posed = 0;
    for (const auto& it : items) {
      posed += it.posed;
      QString text = QString("frame %1").arg(it.frame);
      text += it.score >= 0 ? QString("\nscore %1").arg(it.score, 0, 'f', 2) : QString("\n");
      text += it.posed ? "\nposed" : "\nNOT posed";
      auto* item = new QListWidgetItem(text, this);
      item->setData(Qt::UserRole, it.frame);
    }
    caption->setText(QString("%1 keyframes, %2 posed by SfM (green), %3 not (red). Click one to show it in the video.")
                         .arg(items.size())
                         .arg(posed)
                         .arg(static_cast<int>(items.size()) - posed));
    InBackground<std::vector<QImage>>(
        this, &loads_,
        [case_dir, items] {
          std::vector<QImage> thumbs;
          for (const auto& it : items) thumbs.push_back(Thumbnail(case_dir / it.image, it.posed));
          return thumbs;
        },
        [this](std::vector<QImage> thumbs, const std::string&) {
          for (int i = 0; i < count() && i < static_cast<int>(thumbs.size()); ++i)
            item(i)->setIcon(QIcon(QPixmap::fromImage(thumbs[i])));
        });
  }

 private:
  LoadGeneration loads_;
};

void ShowCloud(View3D* view, QLabel* caption, const fs::path& case_dir) {
  view->Clear();
  try {
    view->AddPointCloud(case_dir / "cloud" / "dense.ply", QColor(200, 200, 200), 2.0);
    const std::vector<recon::KeyframeRecord> keyframes = recon::ReadKeyframes(case_dir);
    const recon::KeyframeCamera kc = recon::ReadKeyframeCamera(case_dir, Eigen::Matrix3d::Identity());
    const double depth = 0.12 * view->SceneDiagonal();
    const int w = static_cast<int>(std::lround(2 * kc.K(0, 2))), h = static_cast<int>(std::lround(2 * kc.K(1, 2)));
    for (const auto& k : keyframes) view->AddFrustum(k.camera_from_world, kc.K, w, h, depth, QColor(52, 152, 219));
    caption->setText(QString("cloud/dense.ply and %1 keyframe cameras, in the SfM frame (arbitrary scale)").arg(keyframes.size()));
  } catch (const std::exception& e) {
    caption->setText(QString("No reconstruction to show: ") + e.what());
  }
  view->ResetCamera();
  view->Render();
}


// The annotations of one keyframe drawn on it: init pairs' 2D points (cyan crosses), the crop
// polygon (white), contour strokes (red) and fragments (yellow).
QImage DrawAnnotations(const fs::path& case_dir, const recon::KeyframeRecord& k, const io::AnnotationContext& ctx) {
  cv::Mat img = cv::imread((case_dir / k.image).string(), cv::IMREAD_COLOR);
  if (img.empty()) return QImage();
  const fs::path ann = case_dir / "annotations";
  auto poly = [&](const io::Polyline2d& line, const cv::Scalar& c, int t, bool closed) {
    std::vector<cv::Point> pts;
    for (const auto& p : line) pts.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
    cv::polylines(img, pts, closed, c, t, cv::LINE_AA);
  };
  if (fs::exists(ann / "contours.json")) {
    for (const auto& c : io::ReadContours(ann / "contours.json", ctx).keyframes) {
      if (c.frame != k.frame) continue;
      for (const auto& s : c.strokes) poly(s, cv::Scalar(40, 40, 230), 1, false);
      for (const auto& f : c.fragments) poly(f, cv::Scalar(0, 230, 255), 2, false);
    }
  }
  if (fs::exists(ann / "crop.json")) {
    for (const auto& lasso : io::ReadCrop(ann / "crop.json", ctx).lassos) {
      if (lasso.frame == k.frame) poly(lasso.polygon, cv::Scalar(255, 255, 255), 2, true);
    }
  }
  if (fs::exists(ann / "init.json")) {
    const io::InitAnnotations init = io::ReadInit(ann / "init.json", ctx);
    if (init.frame == k.frame) {
      for (const auto& pair : init.pairs)
        cv::drawMarker(img, cv::Point(static_cast<int>(pair.pixel.x()), static_cast<int>(pair.pixel.y())),
                       cv::Scalar(255, 255, 0), cv::MARKER_CROSS, 18, 2);
    }
  }
  return ToQImage(img);
}

}  // namespace

void AddReconstructViews(StagePage* page) {
  auto* preview = new VideoPreview;
  page->AddView("Video", preview, [page, preview] { preview->Load(page->case_dir()); });

  auto* strip = new KeyframeStrip;
  auto* strip_caption = new QLabel;
  QObject::connect(strip, &QListWidget::itemClicked, page, [page, preview](QListWidgetItem* item) {
    preview->Show(item->data(Qt::UserRole).toInt());
    page->views()->setCurrentWidget(preview);
  });
  page->AddView("Keyframes", CaptionedView(strip_caption, strip), [page, strip, strip_caption] {
    strip->Load(strip_caption, page->case_dir());
  });

  auto* cloud = new View3D;
  cloud->setObjectName("cloud-view");
  cloud->on_double_click = [page] { page->ToggleMaximised(); };
  auto* cloud_caption = new QLabel;
  page->AddView("Cloud and cameras", CaptionedView(cloud_caption, cloud), [page, cloud, cloud_caption] {
    ShowCloud(cloud, cloud_caption, page->case_dir());
  });
}

void AddAnnotateViews(StagePage* page) {
  // The drawing tools first: the operator's view of this step.
  auto* editor = new AnnotateEditor;
  editor->setObjectName("annotate-editor");
  auto* draw_caption = new QLabel;
  page->AddView("Draw", CaptionedView(draw_caption, editor), [page, editor, draw_caption] {
    try {
      editor->Load(page->case_dir());
      draw_caption->setText("Strokes along the organ's outline (snapped on release), pairs (a click here, then the same point "
                            "on the model), a lasso around the organ (its cloud in the Crop tab), and a tool shaft's two edges "
                            "for the ports. Wheel or pinch: zoom; right or middle drag, two fingers: pan; Ctrl+Z / "
                            "Ctrl+Shift+Z: undo / redo; Esc: drop what is being drawn.");
    } catch (const std::exception& e) {
      draw_caption->setText(QString("Nothing to draw on yet (run Reconstruct): ") + e.what());
    }
  });

  auto* list = new QListWidget;
  list->setObjectName("annotated-keyframes");
  list->setMaximumWidth(200);
  auto* image = new FrameView;
  auto* caption = new QLabel;
  auto* loads = new LoadGeneration;
  QObject::connect(image, &QObject::destroyed, [loads] { delete loads; });
  auto* body = new QWidget;
  auto* layout = new QHBoxLayout(body);
  layout->addWidget(list);
  layout->addWidget(image, 1);
  auto show = [page, list, image, caption, loads] {
    if (!list->currentItem()) return;
    const int frame = list->currentItem()->data(Qt::UserRole).toInt();
    const fs::path case_dir = page->case_dir();
    InBackground<QImage>(
        image, loads,
        [case_dir, frame] {
          for (const auto& k : recon::ReadKeyframes(case_dir)) {
            if (k.frame == frame) return DrawAnnotations(case_dir, k, io::CaseAnnotationContext(case_dir));
          }
          return QImage();
        },
        [image, caption](QImage img, const std::string& error) {
          if (!error.empty()) caption->setText(QString::fromStdString("Cannot draw the annotations: " + error));
          image->SetFrame(std::move(img));
        });
  };
  QObject::connect(list, &QListWidget::currentRowChanged, page, [show](int) { show(); });
  page->AddView("Annotations", CaptionedView(caption, body), [page, list, caption, show] {
    list->clear();
    try {
      const fs::path ann = page->case_dir() / "annotations";
      const bool any = fs::exists(ann / "init.json") || fs::exists(ann / "contours.json");
      caption->setText(any ? "Read-only: init pairs (cyan crosses), crop polygon (white), contour strokes (red) and "
                             "their snapped fragments (yellow); draw and edit them in the Draw tab."
                           : "No annotations yet: on a phantom, Run Annotate simulates them.");
      for (const auto& k : recon::ReadKeyframes(page->case_dir())) {
        auto* item = new QListWidgetItem(QString("frame %1").arg(k.frame), list);
        item->setData(Qt::UserRole, k.frame);
      }
      if (list->count() > 0) list->setCurrentRow(0);
      show();
    } catch (const std::exception& e) {
      caption->setText(QString("No keyframes yet: ") + e.what());
    }
  });
}

}  // namespace resectar::ui
