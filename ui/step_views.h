// The views of the workflow steps (issue 9), added to their StagePage as tabs:
//   Prepare     — the model in 3D (organ, tumours, margins, or the FEM as a wireframe or coloured
//                 by tumour fraction or quality) in the scanner frame with RAS/LPS axes, the
//                 repair report, label-volume slices with the label outlines, and the per-tumour
//                 margin widths (saved to case.json);
//   Reconstruct — the exploration video with a scrubber, the keyframe strip (scores, posed or
//                 not) and the dense cloud with the keyframe cameras' frusta;
//   Annotate    — Draw: the operator's tools (annotate_editor.h); Annotations: the case's
//                 annotations drawn on their keyframes, read-only;
//   Ports       — the case's ports: position, method, 1-σ and views of each (ports_views.cc);
//   ROI track   — seed 001's tracked region: counts, the deformation alarm, the POI's motion plot
//   Safety volume — seed 000's safety area: counts, the gauge's nearest approach, both eyes
//                 and the warped grid (roi_views.cc);
//   Register    — the live convergence plot, the check images as toggled layers, the registered
//                 organ coloured by residual_mm, the per-term figures, and Accept.
// Each view re-reads the case after a run and when the case changes; a view whose files are
// missing says which.
#pragma once

#include <functional>

class QLabel;
class QWidget;

#include <QImage>

namespace resectar::ui {

class StagePage;
class ConvergencePlot;

// A view under its caption (word-wrapped), with an optional control at the caption's right.
QWidget* CaptionedView(QLabel* caption, QWidget* view, QWidget* extra = nullptr);

// Frame `index` of a video a step wrote (< 0 or past the end: its last frame); a null image when
// the file is missing or the frame cannot be read. Throws base::Error for a file that does not open.
QImage VideoFrameAt(const std::filesystem::path& video, std::int64_t index);

void AddPrepareViews(StagePage* page, std::function<void()> case_edited);
void AddReconstructViews(StagePage* page);
void AddAnnotateViews(StagePage* page);
void AddPortsViews(StagePage* page);
// ROI track (stereo cases): the roi-track result, the alarm, the POI's motion, the warped grid.
void AddRoiViews(StagePage* page);
// Safety volume (stereo cases): the safety-volume result — counts, the gauge's nearest approach
// (amber in the warning band, red below it) and both eyes at that frame.
void AddSafetyViews(StagePage* page);
// `accepted` is called after Accept (the window re-checks the Live AR step).
void AddRegisterViews(StagePage* page, ConvergencePlot* plot, std::function<void()> accepted);

}  // namespace resectar::ui
