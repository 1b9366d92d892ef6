// The Ports step's view (step_views.h): the case's incision ports as a table — name, position in
// the laparoscope frame at ports.json's frame, how each was obtained (measured, from the phantom,
// or estimated from shafts with its 1-σ and the views used). The step's form is `ports`' own
// options: enter measured positions (--measured) or estimate from a shafts.json (--shafts; the
// Annotate step's Shaft tool writes annotations/shafts.json).
#include <QHeaderView>
#include <QLabel>
#include <QTableWidget>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/case_manifest.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"

namespace resectar::ui {

void AddPortsViews(StagePage* page) {
  auto* table = new QTableWidget(0, 5);
  table->setObjectName("ports-table");
  table->setHorizontalHeaderLabels({"Port", "Position [mm]", "Method", "1-σ [mm]", "Views"});
  table->horizontalHeader()->setStretchLastSection(true);
  table->setColumnWidth(1, 220);
  table->verticalHeader()->hide();
  table->setEditTriggers(QAbstractItemView::NoEditTriggers);
  auto* caption = new QLabel;
  caption->setWordWrap(true);
  page->AddView("Ports", CaptionedView(caption, table), [page, table, caption] {
    table->setRowCount(0);
    const fs::path c = page->case_dir();
    try {
      const io::CaseManifest m = io::LoadCase(c);
      if (m.ports.empty() || !fs::exists(c / m.ports)) {
        caption->setText("The case has no ports.json yet: enter measured positions (measured) or estimate them from "
                         "the shafts marked in Annotate → Draw (shafts: annotations/shafts.json).");
        return;
      }
      const nlohmann::json j = nlohmann::json::parse(base::ReadFileBytes(c / m.ports));
      caption->setText(QString("%1: positions in the laparoscope frame at exploration frame %2")
                           .arg(QString::fromStdString((c / m.ports).string()))
                           .arg(j.value("frame", 0)));
      const auto& ports = j.at("ports");
      table->setRowCount(static_cast<int>(ports.size()));
      for (std::size_t i = 0; i < ports.size(); ++i) {
        const auto& p = ports[i];
        const int r = static_cast<int>(i);
        const auto& x = p.at("position_mm");
        table->setItem(r, 0, new QTableWidgetItem(QString::fromStdString(p.value("name", ""))));
        table->setItem(r, 1, new QTableWidgetItem(QString("%1, %2, %3").arg(x[0].get<double>(), 0, 'f', 1)
                                                      .arg(x[1].get<double>(), 0, 'f', 1).arg(x[2].get<double>(), 0, 'f', 1)));
        table->setItem(r, 2, new QTableWidgetItem(QString::fromStdString(p.value("method", "—"))));
        QString sigma = "—";
        if (p.contains("sigma_mm")) {
          const auto& s = p["sigma_mm"];
          sigma = QString("%1 / %2 / %3").arg(s[0].get<double>(), 0, 'f', 1).arg(s[1].get<double>(), 0, 'f', 1)
                      .arg(s[2].get<double>(), 0, 'f', 1);
        }
        table->setItem(r, 3, new QTableWidgetItem(sigma));
        table->setItem(r, 4, new QTableWidgetItem(p.contains("views") ? QString::number(p["views"].get<int>()) : "—"));
      }
    } catch (const std::exception& e) {
      caption->setText(QString("The ports do not read: ") + e.what());
    }
  });
}

}  // namespace resectar::ui
