#include "ui/calibration_dialog.h"

#include <QLabel>
#include <QVBoxLayout>

#include "core/base/error.h"
#include "core/base/option_set.h"
#include "core/io/case_manifest.h"
#include "core/pipeline/calibrate_stage.h"
#include "ui/stage_page.h"

namespace resectar::ui {

CalibrationDialog::CalibrationDialog(const std::filesystem::path& case_dir, std::function<void()> on_done, QWidget* parent)
    : QDialog(parent) {
  setWindowTitle("Calibration");
  auto* layout = new QVBoxLayout(this);
  const io::CaseManifest manifest = io::LoadCase(case_dir);
  const std::filesystem::path target = case_dir / (manifest.calibration.empty() ? "calibration/camera.yml" : manifest.calibration);
  auto* intro = new QLabel(QString::fromStdString(
      "Writes the case's " + std::filesystem::relative(target, case_dir).generic_string() +
      " (the one there now is kept as camera.previous.yml). Give pattern views (Images, or a Video) and the Pattern — "
      "chessboard:COLSxROWS:SQUARE_MM, charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT[:legacy] or dots:COLSxROWS:PITCH_MM — "
      "or Import a calibration file or folder (OpenCV, SciKit-Surgery)."));
  intro->setWordWrap(true);
  layout->addWidget(intro);
  auto options = std::make_shared<pipeline::CalibrateOptions>();
  options->out = target.string();
  options->force = true;
  auto set = std::make_shared<base::OptionSet>("calibrate");
  options->Declare(*set);
  StageRunner run = [options, target](const std::filesystem::path&, const base::ProgressCallback& progress,
                                      const base::CancellationToken& cancel) {
    pipeline::CalibrateOptions o = *options;
    o.out = target.string();  // always the case's
    o.force = true;
    // The calibration replaced is kept beside it, until a run succeeds it is untouched.
    const std::filesystem::path previous = target.parent_path() / "camera.previous.yml";
    std::error_code ec;
    const bool had = std::filesystem::exists(target, ec);
    const std::filesystem::path backup = target.parent_path() / ".camera.backup.yml";
    if (had) std::filesystem::copy_file(target, backup, std::filesystem::copy_options::overwrite_existing, ec);
    pipeline::StageResult r = pipeline::RunCalibrate(o, progress, cancel);
    if (had && r.ok()) {
      std::filesystem::rename(backup, previous, ec);
    } else {
      std::filesystem::remove(backup, ec);
    }
    return r;
  };
  page_ = new StagePage("Calibrate", set, run, this);
  page_->SetCase(case_dir);
  page_->on_finished = [on_done](const pipeline::StageResult& r) {
    if (r.ok() && on_done) on_done();
  };
  layout->addWidget(page_, 1);
  resize(1100, 700);
}

}  // namespace resectar::ui
