#pragma once
#include <QWidget>
#include <vtkRenderer.h>
