// The Register step's live convergence plot (issue 9): the energy terms of every Gauss-Newton
// iteration (E_point [mm], E_contour [normalised], E_internal [kPa·mm³] and the weighted total),
// one line per term on a log scale against the iteration, with the stiff-to-flexible levels
// (rigid, level 1..n, final; seed §2.4) marked by vertical lines. Fed live from the solver's
// iteration callback, or read back from registration/iterations.csv.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <QWidget>

namespace resectar::reg {
struct IterationRecord;
}

namespace resectar::ui {

class ConvergencePlot : public QWidget {
 public:
  explicit ConvergencePlot(QWidget* parent = nullptr);
  void Clear();
  // GUI thread only (the solver's callback posts here).
  void Add(const reg::IterationRecord& record);
  // Reads iterations.csv; false (and cleared, with the reason shown) when it cannot.
  bool LoadCsv(const std::filesystem::path& csv);
  int points() const { return static_cast<int>(rows_.size()); }
  QSize sizeHint() const override { return {800, 400}; }

 protected:
  void paintEvent(QPaintEvent* event) override;

 private:
  struct Row {
    std::string level;  // "rigid", "L1", ..., "final"
    double e_point, e_contour, e_internal, total;
  };
  std::vector<Row> rows_;
  QString note_;
};

}  // namespace resectar::ui
