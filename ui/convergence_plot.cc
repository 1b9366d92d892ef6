#include "ui/convergence_plot.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include <QPainter>
#include <QPainterPath>

#include "core/reg/register.h"

namespace resectar::ui {

namespace {

std::string LevelName(const std::string& stage, int level) {
  if (stage == "rigid" || stage == "final") return stage;
  return "L" + std::to_string(level);
}

struct Series {
  const char* name;
  QColor colour;
};
const Series kSeries[4] = {{"E_point [mm]", QColor(52, 152, 219)},
                           {"E_contour", QColor(241, 196, 15)},
                           {"E_internal [kPa·mm³]", QColor(231, 76, 60)},
                           {"total (weighted)", QColor(236, 240, 241)}};

}  // namespace

ConvergencePlot::ConvergencePlot(QWidget* parent) : QWidget(parent) {
  setObjectName("convergence");
  setMinimumSize(400, 250);
}

void ConvergencePlot::Clear() {
  rows_.clear();
  note_.clear();
  update();
}

void ConvergencePlot::Add(const reg::IterationRecord& r) {
  rows_.push_back({LevelName(r.stage, r.level), r.e_point, r.e_contour, r.e_internal, r.total});
  update();
}

bool ConvergencePlot::LoadCsv(const std::filesystem::path& csv) {
  rows_.clear();
  std::ifstream in(csv);
  std::string line;
  if (!in || !std::getline(in, line)) {
    note_ = QString::fromStdString(csv.string() + ": no iteration log yet");
    update();
    return false;
  }
  // The header names the columns; find ours by name rather than position.
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) header.push_back(cell);
  }
  auto col = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  };
  const int c_stage = col("stage"), c_level = col("level"), c_p = col("e_point"), c_c = col("e_contour"),
            c_i = col("e_internal"), c_t = col("total");
  if (std::min({c_stage, c_level, c_p, c_c, c_i, c_t}) < 0) {
    note_ = QString::fromStdString(csv.string() + ": not an iteration log (missing columns)");
    update();
    return false;
  }
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) cells.push_back(cell);
    if (static_cast<int>(cells.size()) < static_cast<int>(header.size())) continue;
    try {
      rows_.push_back({LevelName(cells[c_stage], std::stoi(cells[c_level])), std::stod(cells[c_p]), std::stod(cells[c_c]),
                       std::stod(cells[c_i]), std::stod(cells[c_t])});
    } catch (const std::exception&) {
      note_ = QString::fromStdString(csv.string() + ": malformed row '" + line + "'");
      rows_.clear();
      update();
      return false;
    }
  }
  note_.clear();
  update();
  return true;
}

void ConvergencePlot::paintEvent(QPaintEvent*) {
  QPainter p(this);
  p.fillRect(rect(), QColor(28, 33, 40));
  p.setRenderHint(QPainter::Antialiasing);
  const QRect plot = rect().adjusted(70, 30, -20, -45);
  p.setPen(QColor(120, 130, 140));
  p.drawRect(plot);
  p.setPen(QColor(220, 225, 230));
  p.drawText(QRect(0, 4, width(), 22), Qt::AlignHCenter, "Energy per iteration (log scale)");
  if (rows_.empty()) {
    p.drawText(plot, Qt::AlignCenter, note_.isEmpty() ? "No iterations yet: run the registration." : note_);
    return;
  }
  auto value = [](const Row& r, int s) { return s == 0 ? r.e_point : s == 1 ? r.e_contour : s == 2 ? r.e_internal : r.total; };
  double lo = 1e300, hi = -1e300;
  for (const Row& r : rows_) {
    for (int s = 0; s < 4; ++s) {
      const double v = value(r, s);
      if (v > 0 && std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
    }
  }
  if (lo > hi) lo = 1e-3, hi = 1.0;
  const double l0 = std::floor(std::log10(lo)), l1 = std::max(l0 + 1.0, std::ceil(std::log10(hi)));
  const int n = static_cast<int>(rows_.size());
  auto X = [&](int i) { return plot.left() + (n <= 1 ? 0.0 : plot.width() * double(i) / (n - 1)); };
  auto Y = [&](double v) { return plot.bottom() - plot.height() * (std::log10(v) - l0) / (l1 - l0); };
  // Decades.
  p.setFont(QFont(font().family(), 8));
  for (double d = l0; d <= l1 + 1e-9; d += 1.0) {
    const double y = Y(std::pow(10.0, d));
    p.setPen(QPen(QColor(60, 68, 78), 1, Qt::DotLine));
    p.drawLine(QPointF(plot.left(), y), QPointF(plot.right(), y));
    p.setPen(QColor(180, 186, 192));
    p.drawText(QRectF(0, y - 8, plot.left() - 6, 16), Qt::AlignRight | Qt::AlignVCenter,
               QString("1e%1").arg(static_cast<int>(d)));
  }
  // Levels: a line where one starts, labelled.
  for (int i = 0; i < n; ++i) {
    if (i > 0 && rows_[i].level == rows_[i - 1].level) continue;
    p.setPen(QPen(QColor(130, 140, 150), 1, Qt::DashLine));
    p.drawLine(QPointF(X(i), plot.top()), QPointF(X(i), plot.bottom()));
    p.setPen(QColor(200, 205, 210));
    p.drawText(QPointF(X(i) + 3, plot.top() + 12), QString::fromStdString(rows_[i].level));
  }
  for (int s = 0; s < 4; ++s) {
    QPainterPath path;
    bool started = false;
    for (int i = 0; i < n; ++i) {
      const double v = value(rows_[i], s);
      if (!(v > 0) || !std::isfinite(v)) {
        started = false;  // a term that is off at this level (E_internal while rigid) leaves a gap
        continue;
      }
      const QPointF pt(X(i), Y(v));
      if (started) path.lineTo(pt); else path.moveTo(pt);
      started = true;
    }
    p.setPen(QPen(kSeries[s].colour, s == 3 ? 2.0 : 1.6));
    p.drawPath(path);
  }
  // Legend along the bottom.
  int x = plot.left();
  for (const Series& s : kSeries) {
    p.fillRect(QRect(x, height() - 28, 18, 4), s.colour);
    p.setPen(QColor(220, 225, 230));
    p.drawText(QPoint(x + 24, height() - 22), s.name);
    x += 40 + p.fontMetrics().horizontalAdvance(s.name);
  }
  p.setPen(QColor(180, 186, 192));
  p.drawText(QRect(plot.left(), height() - 18, plot.width(), 16), Qt::AlignRight, QString("%1 iterations").arg(n));
}

}  // namespace resectar::ui
