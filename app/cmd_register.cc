// `resectar register --case DIR`: the initial deformable registration (core paper §2.3):
// contour fragments, PnP + scale, rigid baseline, stiff-to-flexible Gauss-Newton -> registration/.
#include "app/commands.h"

namespace resectar::app {

Command RegisterCommand() {
  return CaseCommand<reg::CaseRegisterOptions>(
      "register", "initial deformable registration: contours, PnP + scale, stiff-to-flexible Gauss-Newton",
      "case folder", pipeline::RunRegister);
}

}  // namespace resectar::app
