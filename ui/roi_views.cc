// The ROI track step's views (issue 19 item 3): the result of `roi-track` on the case — the
// frame counts, the deformation alarm (red, "re-register", when the tissue under the region
// deformed), the point of interest's motion plot, and the left eye with the warped grid at the
// first alarm (or the last frame).
#include <QLabel>
#include <QPixmap>
#include <QScrollArea>
#include <QVBoxLayout>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/base/file_util.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"

namespace resectar::ui {

void AddRoiViews(StagePage* page) {
  auto* caption = new QLabel;
  caption->setObjectName("roi-caption");
  caption->setWordWrap(true);
  caption->setTextFormat(Qt::RichText);
  auto* plot = new QLabel;
  plot->setObjectName("roi-plot");
  plot->setAlignment(Qt::AlignCenter);
  auto* frame = new FrameView;
  frame->setObjectName("roi-frame");
  auto* body = new QWidget;
  auto* layout = new QVBoxLayout(body);
  layout->setContentsMargins(0, 0, 0, 0);
  layout->addWidget(frame, 3);
  layout->addWidget(plot, 2);
  page->AddView("Region", CaptionedView(caption, body), [page, caption, plot, frame] {
    const fs::path dir = page->case_dir() / "roi";
    plot->clear();
    frame->SetFrame(QImage());
    if (!fs::exists(dir / "roi.json")) {
      caption->setText("No ROI track yet: give the point of interest (a left-image pixel X,Y of live frame N, on "
                       "visible tissue detail) and Run. Needs a stereo case: a stereo calibration and both eyes' live videos.");
      return;
    }
    try {
      const nlohmann::json j = nlohmann::json::parse(base::ReadFileBytes(dir / "roi.json"));
      const int frames = j.value("frames", 0), valid = j.value("poi_valid_frames", 0), alarms = j.value("alarm_frames", 0);
      const int first = j.value("first_alarm_frame", -1), start = j.value("frame", 0);
      QString text = QString("Region of %1 px around (%2, %3) from live frame %4: the point of interest triangulated in %5 of %6 "
                             "frames (%7 control points, %8).")
                         .arg(j.value("size_px", 0))
                         .arg(j.at("point_px")[0].get<double>(), 0, 'f', 0)
                         .arg(j.at("point_px")[1].get<double>(), 0, 'f', 0)
                         .arg(start)
                         .arg(valid)
                         .arg(frames)
                         .arg(j.value("control_points", 0))
                         .arg(QString::fromStdString(j.value("similarity", "")));
      if (alarms > 0) {
        text += QString("<br><b><font color='#e67e22'>Tissue deforming under the region in %1 frames (first at frame %2): the "
                        "rigid tracking of the organ does not hold there — re-register.</font></b>")
                    .arg(alarms)
                    .arg(first);
      } else {
        text += "<br>No deformation alarm: the region moved as a rigid surface does.";
      }
      caption->setText(text);
      const cv::Mat png = cv::imread((dir / "motion.png").string(), cv::IMREAD_COLOR);
      if (!png.empty()) plot->setPixmap(QPixmap::fromImage(ToQImage(png)).scaledToHeight(260, Qt::SmoothTransformation));
      frame->SetFrame(VideoFrameAt(dir / "grid.avi", first >= 0 ? first - start : -1));
    } catch (const std::exception& e) {
      caption->setText(QString("roi/ cannot be read: ") + e.what());
    }
  });
}

}  // namespace resectar::ui
