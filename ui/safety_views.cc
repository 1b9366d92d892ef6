// The Safety volume step's views (issue 19 item 2): the result of `safety-volume` on the case —
// the frame counts, the gauge's nearest approach (amber in the warning band, red below it), and
// both eyes of the overlay at that frame (the area, the volume, the tool tips, the gauge).
#include <QLabel>
#include <QVBoxLayout>

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/file_util.h"
#include "core/track/safety_case.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"

namespace resectar::ui {

void AddSafetyViews(StagePage* page) {
  auto* caption = new QLabel;
  caption->setObjectName("safety-caption");
  caption->setWordWrap(true);
  caption->setTextFormat(Qt::RichText);
  auto* frame = new FrameView;
  frame->setObjectName("safety-frame");
  page->AddView("Safety volume", CaptionedView(caption, frame), [page, caption, frame] {
    const fs::path dir = page->case_dir() / "safety";
    frame->SetFrame(QImage());
    if (!fs::exists(dir / "safety.json") || !fs::exists(dir / "track.csv")) {
      caption->setText("No safety volume yet: give the safety area (an area.json polygon drawn on a left live frame; "
                       "--simulate on a phantom) and, for the gauge, the instrument tips, then Run. Needs a stereo case.");
      return;
    }
    try {
      const nlohmann::json j = nlohmann::json::parse(base::ReadFileBytes(dir / "safety.json"));
      const std::vector<track::SafetyTrackRow> rows = track::ReadSafetyTrack(dir / "track.csv");
      int shown = 0, lost = 0, warning = 0, danger = 0, nearest_row = -1;
      double nearest = INFINITY;
      const double near_mm = j.at("gauge_mm").at(0).get<double>(), far_mm = j.at("gauge_mm").at(1).get<double>();
      for (std::size_t i = 0; i < rows.size(); ++i) {
        const auto& r = rows[i];
        shown += r.volume_frame >= 0;
        lost += r.status == "lost";
        double d = INFINITY;
        for (const auto& [tool, dist] : r.tools) d = std::min(d, dist.second);
        if (r.volume_frame < 0 || !std::isfinite(d)) continue;
        warning += d >= near_mm && d <= far_mm;
        danger += d < near_mm;
        if (d < nearest) {
          nearest = d;
          nearest_row = static_cast<int>(i);
        }
      }
      QString text = QString("Safety area from live frame %1 (%2 volume): shown in %3 of %4 frames, lost in %5; %6 reconstructions.")
                         .arg(j.value("area_frame", 0))
                         .arg(QString::fromStdString(j.value("shape", "")))
                         .arg(shown)
                         .arg(rows.size())
                         .arg(lost)
                         .arg(j.value("reconstructions", 0));
      if (nearest_row >= 0) {
        const QString colour = nearest < near_mm ? "#e74c3c" : (nearest <= far_mm ? "#e67e22" : "#27ae60");
        text += QString("<br><b><font color='%1'>Nearest instrument approach %2 mm at frame %3</font></b> — %4 frames in the "
                        "warning band (%5–%6 mm), %7 closer.")
                    .arg(colour)
                    .arg(nearest, 0, 'f', 1)
                    .arg(rows[nearest_row].frame)
                    .arg(warning)
                    .arg(near_mm, 0, 'f', 0)
                    .arg(far_mm, 0, 'f', 0)
                    .arg(danger);
      } else {
        text += "<br>No instrument tips were given: the gauge is off.";
      }
      caption->setText(text);
      frame->SetFrame(VideoFrameAt(dir / "overlay.avi", nearest_row));
    } catch (const std::exception& e) {
      caption->setText(QString("safety/ cannot be read: ") + e.what());
    }
  });
}

}  // namespace resectar::ui
