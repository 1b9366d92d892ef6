// The Replay step (issue 10): a recorded session of the case (sessions/<UTC>/, written by Live
// AR's Record or `track --record`) played back through track::SessionPlayer — the frames as they
// were shown (the same renderer, poses, settings and marker dots), or with the tumour blending
// only, or nothing of the model; layers can be turned off. A timeline with the session's events
// as ticks (settings changes, marker dots, notes), play/pause, step, speed 0.25–4×, jump to an
// event; the marker dots with their distance to the guidance ring. And a study file's table
// (eval/study.h): per group the outcomes, the negative-margin rate with its 95 % interval, and
// Fisher's exact p between groups.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <QWidget>

#include "core/track/session.h"

class QCheckBox;
class QComboBox;
class QLabel;
class QListWidget;
class QPushButton;
class QTableWidget;
class QTimer;

namespace resectar::ui {

namespace fs = std::filesystem;
class FrameView;

// The timeline: the recorded frames as a bar, the events as ticks, the playhead; a click seeks.
class TimelineBar : public QWidget {
 public:
  explicit TimelineBar(QWidget* parent = nullptr);
  void SetSession(int first_frame, int last_frame, std::vector<std::pair<int, std::string>> events);  // (frame, type)
  void SetPosition(int frame);
  std::function<void(int frame)> on_seek;
  // The widget x of a frame (for tests).
  int XOf(int frame) const;

 protected:
  void paintEvent(QPaintEvent* event) override;
  void mousePressEvent(QMouseEvent* event) override;

 private:
  int first_ = 0, last_ = 0, position_ = 0;
  std::vector<std::pair<int, std::string>> events_;
};

class ReplayPage : public QWidget {
 public:
  explicit ReplayPage(QWidget* parent = nullptr);
  ~ReplayPage() override;
  void SetCase(const fs::path& case_dir);
  // Opens a session folder; "" or why not (also shown).
  std::string OpenSession(const fs::path& session_dir);
  // Shows recorded row `row` (clamped).
  void ShowRow(int row);
  int row() const { return row_; }
  int rows() const;
  void Play();
  void Pause();
  bool playing() const;
  void SetSpeed(double factor);  // 0.25–4
  // Jumps to the session's event `index` (its frame); false when there is none.
  bool JumpToEvent(int index);
  void SetVisualisation(track::ReplayVisualisation v);
  // Reads a study file into the table; "" or the error (also shown).
  std::string OpenStudy(const fs::path& study);
  FrameView* view() const { return view_; }
  TimelineBar* timeline() const { return timeline_; }
  const track::SessionPlayer* player() const { return player_.get(); }

 private:
  void Render();
  void ListSessions();

  fs::path case_dir_;
  std::unique_ptr<track::SessionPlayer> player_;
  int row_ = 0;
  double speed_ = 1.0;
  track::ReplayVisualisation visualisation_ = track::ReplayVisualisation::kRecorded;
  track::ReplayLayers layers_;
  FrameView* view_ = nullptr;
  TimelineBar* timeline_ = nullptr;
  QComboBox* sessions_ = nullptr;
  QComboBox* visualisation_box_ = nullptr;
  QComboBox* speed_box_ = nullptr;
  QLabel* info_ = nullptr;
  QLabel* frame_label_ = nullptr;
  QPushButton* play_ = nullptr;
  QListWidget* events_ = nullptr;
  QTableWidget* markers_ = nullptr;
  QTableWidget* study_ = nullptr;
  QLabel* study_info_ = nullptr;
  QTimer* timer_ = nullptr;
};

}  // namespace resectar::ui
