// A wrong arrow: base is the bottom of core.
#include "core/reg/register.h"
