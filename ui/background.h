// View loads that would stall the event loop (decoding keyframe PNGs, rasterising check images)
// run on Qt's global thread pool; the result comes back to the GUI thread as a queued call, and
// is dropped when its widget is gone or a newer load started meanwhile. Qt's pool waits for its
// threads when the application exits.
#pragma once

#include <exception>
#include <functional>
#include <memory>
#include <string>

#include <QCoreApplication>
#include <QPointer>
#include <QThreadPool>

namespace resectar::ui {

// Newer loads of one view supersede older ones.
class LoadGeneration {
 public:
  int Next() { return ++current_; }
  bool IsCurrent(int g) const { return g == current_; }

 private:
  int current_ = 0;
};

// Runs `work` on a worker; then, on the GUI thread and only while `owner` exists and `generation`
// is still the newest of `loads`, `done(result, error)` with error empty on success (a base::Error
// or any std::exception's message otherwise).
template <typename T>
void InBackground(QObject* owner, LoadGeneration* loads, std::function<T()> work,
                  std::function<void(T result, const std::string& error)> done) {
  QPointer<QObject> guard(owner);
  const int generation = loads->Next();
  QThreadPool::globalInstance()->start([guard, loads, generation, work = std::move(work), done = std::move(done)] {
    auto result = std::make_shared<T>();
    auto error = std::make_shared<std::string>();
    try {
      *result = work();
    } catch (const std::exception& e) {
      *error = e.what();
    }
    QMetaObject::invokeMethod(
        QCoreApplication::instance(),
        [guard, loads, generation, result, error, done] {
          if (guard && loads->IsCurrent(generation)) done(std::move(*result), *error);
        },
        Qt::QueuedConnection);
  });
}

}  // namespace resectar::ui
