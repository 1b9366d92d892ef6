// `resectar localize --case DIR [--colour blue|green|hsv:…]`: a coloured lesion segmented in the
// posed keyframes and triangulated (issue 18 item 6, seed 002 §4.3) -> lesion/.
#include "app/commands.h"

namespace resectar::app {

Command LocalizeCommand() {
  return CaseCommand<recon::LocalizeOptions>("localize", "a coloured lesion in the keyframes -> its centre in the reference frame",
                                             "case folder", pipeline::RunLocalize);
}

}  // namespace resectar::app
