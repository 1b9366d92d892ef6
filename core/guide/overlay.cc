#include "core/guide/overlay.h"

#include <algorithm>
#include <memory>
#include <cmath>
#include <array>
#include <limits>
#include <map>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/thread_pool.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/surface_ops.h"

namespace resectar::guide {

using nlohmann::json;

bool OverlayOptions::Check() const {
  RESECTAR_CHECK_OPTION(tumour_alpha >= 0 && tumour_alpha <= 1 && wire_alpha >= 0 && wire_alpha <= 1);
  RESECTAR_CHECK_OPTION(organ_wire_triangles >= 50 && margin_wire_triangles >= 20);
  RESECTAR_CHECK_OPTION(ring_thickness_px >= 1 && ring_thickness_px <= 20);
  RESECTAR_CHECK_OPTION(hidden_tolerance_mm >= 0 && visibility_downsample >= 1 && visibility_downsample <= 16);
  return true;
}

std::vector<OverlayRing> ComputeRings(const geometry::TriMesh& organ, const std::vector<OverlayTumour>& tumours,
                                      const std::vector<io::Port>& ports, const RingOptions& options) {
  // Every (tumour, port) ring is independent: computed in parallel, listed tumour by tumour.
  std::vector<OverlayRing> rings(tumours.size() * ports.size());
  base::SharedThreadPool().ParallelFor(0, static_cast<std::ptrdiff_t>(rings.size()), [&](std::ptrdiff_t n) {
    const std::size_t i = static_cast<std::size_t>(n) / ports.size();
    const io::Port& p = ports[static_cast<std::size_t>(n) % ports.size()];
    std::vector<const geometry::TriMesh*> others;
    for (std::size_t k = 0; k < tumours.size(); ++k) {
      if (k != i) others.push_back(&tumours[k].tumour);
    }
    OverlayRing& r = rings[static_cast<std::size_t>(n)];
    r.tumour = static_cast<int>(i);
    r.port = p.name;
    r.ring = ComputeGuidanceRing(organ, tumours[i].margin, p.position, others, options);
  });
  return rings;
}

json RingsToJson(const std::vector<OverlayRing>& rings, const std::vector<OverlayTumour>& tumours,
                 const std::string& frame) {
  json out = json::array();
  for (const OverlayRing& r : rings) {
    json loops = json::array();
    for (const RingLoop& loop : r.ring.loops) {
      json l = json::array();
      for (const Eigen::Vector3d& q : loop) l.push_back({q.x(), q.y(), q.z()});
      loops.push_back(std::move(l));
    }
    const bool named = r.tumour >= 0 && r.tumour < static_cast<int>(tumours.size());
    out.push_back({{"tumour", named ? tumours[r.tumour].name : "T" + std::to_string(r.tumour + 1)},
                   {"margin_mm", named ? tumours[r.tumour].margin_mm : 5.0},
                   {"port", r.port},
                   {"status", RingStatusName(r.ring.status)},
                   {"message", r.ring.message},
                   {"perimeter_mm", r.ring.perimeter_mm},
                   {"off_organ_fraction", r.ring.off_organ_fraction},
                   {"blocked_fraction", r.ring.blocked_fraction},
                   {"loops", std::move(loops)}});
  }
  return {{"units", "mm"}, {"frame", frame}, {"rings", std::move(out)}};
}

std::vector<OverlayRing> RingsFromJson(const json& j, const std::vector<std::string>& names, const std::string& source) {
  if (!j.is_object() || !j.contains("rings") || !j["rings"].is_array()) {
    throw base::FormatError(source, "no \"rings\" array");
  }
  std::vector<OverlayRing> rings;
  const json& arr = j["rings"];
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string field = "rings[" + std::to_string(i) + "]";
    const json& rj = arr[i];
    try {
      OverlayRing r;
      const std::string tumour = rj.at("tumour").get<std::string>();
      if (names.empty()) {
        r.tumour = static_cast<int>(i);
      } else {
        const auto it = std::find(names.begin(), names.end(), tumour);
        if (it == names.end()) throw base::FormatError(source, field + ".tumour \"" + tumour + "\" is not a tumour of the case");
        r.tumour = static_cast<int>(it - names.begin());
      }
      r.port = rj.at("port").get<std::string>();
      const std::string status = rj.at("status").get<std::string>();
      bool known = false;
      for (RingStatus s : {RingStatus::kOk, RingStatus::kOffOrgan, RingStatus::kBlocked, RingStatus::kNoRegion}) {
        if (status == RingStatusName(s)) {
          r.ring.status = s;
          known = true;
        }
      }
      if (!known) throw base::FormatError(source, field + ".status \"" + status + "\" is not a ring status");
      r.ring.message = rj.value("message", "");
      r.ring.perimeter_mm = rj.value("perimeter_mm", 0.0);
      r.ring.off_organ_fraction = rj.value("off_organ_fraction", 0.0);
      r.ring.blocked_fraction = rj.value("blocked_fraction", 0.0);
      for (const json& lj : rj.at("loops")) {
        RingLoop loop;
        for (const json& q : lj) {
          const Eigen::Vector3d p(q.at(0).get<double>(), q.at(1).get<double>(), q.at(2).get<double>());
          if (!p.allFinite()) throw base::FormatError(source, field + " has a non-finite ring point");
          loop.push_back(p);
        }
        r.ring.loops.push_back(std::move(loop));
      }
      rings.push_back(std::move(r));
    } catch (const json::exception& e) {
      throw base::FormatError(source, field + ": " + e.what());
    }
  }
  return rings;
}

cv::Scalar OverlayRenderer::TumourColour(int index) {
  // BGR: amber, cyan, magenta, lime, then repeating; bright against red tissue.
  static const cv::Scalar kPalette[] = {{0, 210, 255}, {255, 220, 0}, {255, 80, 255}, {60, 255, 60}};
  return kPalette[((index % 4) + 4) % 4];
}

namespace {

struct Wire {
  geometry::TriMesh mesh;
  std::vector<std::array<int, 2>> edges;        // vertex pairs
  std::vector<std::array<int, 2>> edge_faces;   // adjacent faces (second −1 on a border)
};

Wire MakeWire(const geometry::TriMesh& mesh, int triangles) {
  Wire w;
  w.mesh = mesh.F.rows() > triangles ? geometry::DecimateSurface(mesh, triangles) : mesh;
  std::map<std::pair<int, int>, int> index;
  for (Eigen::Index f = 0; f < w.mesh.F.rows(); ++f) {
    for (int e = 0; e < 3; ++e) {
      int a = w.mesh.F(f, e), b = w.mesh.F(f, (e + 1) % 3);
      if (a > b) std::swap(a, b);
      const auto [it, fresh] = index.emplace(std::make_pair(a, b), static_cast<int>(w.edges.size()));
      if (fresh) {
        w.edges.push_back({a, b});
        w.edge_faces.push_back({static_cast<int>(f), -1});
      } else {
        w.edge_faces[it->second][1] = static_cast<int>(f);
      }
    }
  }
  return w;
}

cv::Rect Bounds(const std::vector<cv::Point2f>& px, const std::vector<unsigned char>& ok, const cv::Size& size, int pad) {
  float x0 = 1e9f, y0 = 1e9f, x1 = -1e9f, y1 = -1e9f;
  for (std::size_t i = 0; i < px.size(); ++i) {
    if (!ok[i]) continue;
    x0 = std::min(x0, px[i].x);
    y0 = std::min(y0, px[i].y);
    x1 = std::max(x1, px[i].x);
    y1 = std::max(y1, px[i].y);
  }
  if (x1 < x0) return {};
  const cv::Rect r(cv::Point(static_cast<int>(std::floor(x0)) - pad, static_cast<int>(std::floor(y0)) - pad),
                   cv::Point(static_cast<int>(std::ceil(x1)) + pad + 1, static_cast<int>(std::ceil(y1)) + pad + 1));
  return r & cv::Rect(0, 0, size.width, size.height);
}

// frame = (1 − α)·frame + α·layer inside roi, in 8-bit fixed point (cv::addWeighted converts to
// float and was the overlay's largest cost); pixels where the layer equals the frame are
// left as they are.
void Blend(cv::Mat* frame, const cv::Mat& layer, const cv::Rect& roi, double alpha) {
  if (roi.area() <= 0) return;
  const unsigned a = static_cast<unsigned>(std::lround(alpha * 256)), b = 256u - a;
  for (int y = roi.y; y < roi.y + roi.height; ++y) {
    unsigned char* __restrict d = frame->ptr<unsigned char>(y) + 3 * roi.x;
    const unsigned char* __restrict l = layer.ptr<unsigned char>(y) + 3 * roi.x;
    const int n = 3 * roi.width;
    for (int i = 0; i < n; ++i) {
      d[i] = static_cast<unsigned char>((static_cast<unsigned>(d[i]) * b + static_cast<unsigned>(l[i]) * a + 128u) >> 8);
    }
  }
}

cv::Point Fixed(const cv::Point2f& p) {  // 4 fractional bits for OpenCV's sub-pixel drawing
  return {static_cast<int>(std::lround(p.x * 16)), static_cast<int>(std::lround(p.y * 16))};
}

// A thick segment as one filled quad, extended by half the width at both ends so that
// consecutive segments join: a tenth of the cost of cv::line's round caps.
void Segment(cv::Mat* img, const cv::Point2f& a, const cv::Point2f& b, double width, const cv::Scalar& colour) {
  cv::Point2f d = b - a;
  const double len = std::hypot(d.x, d.y);
  if (len < 1e-6) return;
  d *= static_cast<float>(0.5 * width / len);
  const cv::Point2f nrm(-d.y, d.x);
  const cv::Point q[4] = {Fixed(a - d + nrm), Fixed(b + d + nrm), Fixed(b + d - nrm), Fixed(a - d - nrm)};
  cv::fillConvexPoly(*img, q, 4, colour, cv::LINE_AA, 4);
}

}  // namespace

struct OverlayRenderer::Impl {
  cv::Mat K, D;
  Wire organ_wire;
  std::vector<Wire> margin_wires;
  geometry::PinholeCamera depth_camera;
  geometry::RenderBuffers depth;
  double max_tan_x = 0, max_tan_y = 0;  // the field of view with some slack: points beyond are not projected
  // Scratch, reused per frame.
  std::vector<cv::Point3f> obj;
  std::vector<cv::Point2f> px;
  std::vector<Eigen::Vector3d> cam;
  std::vector<unsigned char> ok;
  cv::Mat layer;
  Legend legend;

  // Projects V (reference frame) under T into distorted pixels; ok[i] = 0 for points behind
  // the camera or far outside the view (where the distortion polynomial folds back).
  void Project(const Eigen::MatrixX3d& V, const Eigen::Isometry3d& T, const cv::Mat& rvec, const cv::Mat& tvec) {
    const int n = static_cast<int>(V.rows());
    obj.resize(n);
    cam.resize(n);
    ok.assign(n, 1);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = V.row(i).transpose();
      cam[i] = T * p;
      obj[i] = cv::Point3f(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
      const Eigen::Vector3d& c = cam[i];
      if (c.z() <= 1.0 || std::abs(c.x() / c.z()) > max_tan_x || std::abs(c.y() / c.z()) > max_tan_y) ok[i] = 0;
    }
    px.clear();
    if (n > 0) cv::projectPoints(obj, rvec, tvec, K, D, px);
  }
};

OverlayRenderer::OverlayRenderer(OverlayScene scene, const io::CameraIntrinsics& camera, const OverlayOptions& options)
    : scene_(std::move(scene)), camera_(camera), options_(options), impl_(std::make_unique<Impl>()) {
  base::CheckOptions(options_, "overlay");
  impl_->K = (cv::Mat_<double>(3, 3) << camera.K(0, 0), camera.K(0, 1), camera.K(0, 2), camera.K(1, 0), camera.K(1, 1),
              camera.K(1, 2), camera.K(2, 0), camera.K(2, 1), camera.K(2, 2));
  impl_->D = cv::Mat::zeros(static_cast<int>(std::max<Eigen::Index>(4, camera.distortion.size())), 1, CV_64F);
  for (Eigen::Index i = 0; i < camera.distortion.size(); ++i) impl_->D.at<double>(static_cast<int>(i)) = camera.distortion[i];
  if (scene_.organ.F.rows() > 0) impl_->organ_wire = MakeWire(scene_.organ, options_.organ_wire_triangles);
  for (const OverlayTumour& t : scene_.tumours) impl_->margin_wires.push_back(MakeWire(t.margin, options_.margin_wire_triangles));
  const int ds = options_.visibility_downsample;
  impl_->depth_camera = geometry::PinholeCamera::FromK(camera.K, (camera.width + ds - 1) / ds, (camera.height + ds - 1) / ds);
  impl_->depth_camera.fx /= ds;
  impl_->depth_camera.fy /= ds;
  impl_->depth_camera.cx = (camera.K(0, 2) + 0.5) / ds - 0.5;
  impl_->depth_camera.cy = (camera.K(1, 2) + 0.5) / ds - 0.5;
  impl_->max_tan_x = 1.3 * std::max(camera.K(0, 2), camera.width - camera.K(0, 2)) / camera.K(0, 0);
  impl_->max_tan_y = 1.3 * std::max(camera.K(1, 2), camera.height - camera.K(1, 2)) / camera.K(1, 1);
}

OverlayRenderer::~OverlayRenderer() = default;

namespace {

void PoseToCv(const Eigen::Isometry3d& T, cv::Mat* rvec, cv::Mat* tvec) {
  cv::Mat R(3, 3, CV_64F);
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) R.at<double>(a, b) = T.linear()(a, b);
  cv::Rodrigues(R, *rvec);
  *tvec = (cv::Mat_<double>(3, 1) << T.translation().x(), T.translation().y(), T.translation().z());
}

}  // namespace

std::vector<OverlayRenderer::ProjectedLoop> OverlayRenderer::ProjectRings(const Eigen::Isometry3d& camera_from_reference) {
  std::vector<ProjectedLoop> out;
  cv::Mat rvec, tvec;
  PoseToCv(camera_from_reference, &rvec, &tvec);
  bool rendered = false;
  for (std::size_t r = 0; r < scene_.rings.size(); ++r) {
    const OverlayRing& ring = scene_.rings[r];
    if (!options_.port.empty() && ring.port != options_.port) continue;
    if (ring.ring.status != RingStatus::kOk && ring.ring.status != RingStatus::kBlocked) continue;
    for (const RingLoop& loop : ring.ring.loops) {
      if (!rendered && impl_->organ_wire.mesh.F.rows() > 0) {
        geometry::RasterOptions ro;
        ro.cull_back_faces = true;
        geometry::Rasterize(impl_->organ_wire.mesh, camera_from_reference, impl_->depth_camera, &impl_->depth, ro);
        rendered = true;
      }
      Eigen::MatrixX3d V(loop.size(), 3);
      for (std::size_t i = 0; i < loop.size(); ++i) V.row(static_cast<Eigen::Index>(i)) = loop[i].transpose();
      impl_->Project(V, camera_from_reference, rvec, tvec);
      ProjectedLoop pl;
      pl.ring = static_cast<int>(r);
      pl.px = impl_->px;
      pl.visible.assign(loop.size(), 0);
      for (std::size_t i = 0; i < loop.size(); ++i) {
        if (!impl_->ok[i]) {
          pl.visible[i] = 2;  // behind the camera or far outside the view: not drawn
          continue;
        }
        if (!rendered) {
          pl.visible[i] = 1;  // no organ surface to hide it
          continue;
        }
        const Eigen::Vector2d q = impl_->depth_camera.Project(impl_->cam[i]);
        const int x = static_cast<int>(std::lround(q.x())), y = static_cast<int>(std::lround(q.y()));
        if (x < 0 || y < 0 || x >= impl_->depth_camera.width || y >= impl_->depth_camera.height) {
          pl.visible[i] = 2;  // outside the image: neither drawn solid nor dashed
          continue;
        }
        // The organ's depth at the point's pixel; a point is hidden when the organ lies in front
        // of it by more than the tolerance plus what the surface's slope can give within the
        // pixel's footprint at 1/ds resolution (up to 3 footprints of depth, about 70°). On a
        // background pixel (the ring on the silhouette) nothing hides it.
        const float d = impl_->depth.depth[impl_->depth.index(x, y)];
        const double footprint = impl_->cam[i].z() / impl_->depth_camera.fx;
        pl.visible[i] = !std::isfinite(d) || impl_->cam[i].z() <= d + options_.hidden_tolerance_mm + 3.0 * footprint ? 1 : 0;
      }
      out.push_back(std::move(pl));
    }
  }
  return out;
}

void OverlayRenderer::Draw(cv::Mat* frame, const Eigen::Isometry3d& camera_from_reference, const OverlayStatus& status) {
  if (!frame || frame->empty() || frame->type() != CV_8UC3) throw base::InputError("overlay: the frame is not 8-bit BGR");
  const cv::Size size = frame->size();
  const double font_scale = std::max(0.45, size.height / 1100.0);
  const int text_thick = size.height >= 600 ? 2 : 1;
  if (status.confident) {
    // The legend (drawn once, pasted per frame) first: the model, rings above all, goes over it.
    if (options_.legend) {
      if (impl_->legend.empty()) impl_->legend = RenderLegend(size);
      impl_->legend.Paste(frame);
    }
    cv::Mat rvec, tvec;
    PoseToCv(camera_from_reference, &rvec, &tvec);
    Impl& im = *impl_;
    // Wireframes (organ, then margins), front-facing edges only, blended.
    cv::Rect wire_roi;
    auto draw_wire = [&](const Wire& w, const cv::Scalar& colour) {
      if (w.mesh.F.rows() == 0) return;
      im.Project(w.mesh.V, camera_from_reference, rvec, tvec);
      std::vector<unsigned char> front(w.mesh.F.rows(), 0);
      for (Eigen::Index f = 0; f < w.mesh.F.rows(); ++f) {
        const Eigen::Vector3d& a = im.cam[w.mesh.F(f, 0)];
        const Eigen::Vector3d n = (im.cam[w.mesh.F(f, 1)] - a).cross(im.cam[w.mesh.F(f, 2)] - a);
        front[f] = n.dot(a) < 0;
      }
      if (im.layer.size() != size) im.layer.create(size, CV_8UC3);
      for (std::size_t e = 0; e < w.edges.size(); ++e) {
        const auto& ef = w.edge_faces[e];
        if (!front[ef[0]] && (ef[1] < 0 || !front[ef[1]])) continue;
        const int a = w.edges[e][0], b = w.edges[e][1];
        if (!im.ok[a] || !im.ok[b]) continue;
        cv::line(im.layer, Fixed(im.px[a]), Fixed(im.px[b]), colour, 1, cv::LINE_8, 4);  // blended: no need for anti-aliasing
      }
      wire_roi |= Bounds(im.px, im.ok, size, 2);
    };
    // The layer starts as a copy of the frame only where something is drawn: copy lazily by ROI.
    im.layer.create(size, CV_8UC3);
    frame->copyTo(im.layer);
    if (options_.organ_wireframe) draw_wire(im.organ_wire, cv::Scalar(235, 235, 235));
    if (options_.margin_wireframe) {
      for (std::size_t t = 0; t < im.margin_wires.size(); ++t) draw_wire(im.margin_wires[t], TumourColour(static_cast<int>(t)));
    }
    Blend(frame, im.layer, wire_roi, options_.wire_alpha);
    // Tumours solid, flat-shaded by the angle to the view, far faces first, blended.
    if (wire_roi.area() > 0) (*frame)(wire_roi).copyTo(im.layer(wire_roi));
    cv::Rect tumour_roi;
    for (std::size_t t = 0; options_.tumours && t < scene_.tumours.size(); ++t) {
      const geometry::TriMesh& m = scene_.tumours[t].tumour;
      if (m.F.rows() == 0) continue;
      im.Project(m.V, camera_from_reference, rvec, tvec);
      std::vector<std::pair<double, int>> order;
      order.reserve(m.F.rows());
      std::vector<double> shade(m.F.rows(), 0.0);
      for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
        const int i0 = m.F(f, 0), i1 = m.F(f, 1), i2 = m.F(f, 2);
        if (!im.ok[i0] || !im.ok[i1] || !im.ok[i2]) continue;
        const Eigen::Vector3d& a = im.cam[i0];
        const Eigen::Vector3d n = (im.cam[i1] - a).cross(im.cam[i2] - a);
        const Eigen::Vector3d c = (a + im.cam[i1] + im.cam[i2]) / 3.0;
        const double facing = -n.normalized().dot(c.normalized());
        if (facing <= 0) continue;
        shade[f] = 0.45 + 0.55 * facing;
        order.emplace_back(-c.z(), static_cast<int>(f));
      }
      std::sort(order.begin(), order.end());
      const cv::Scalar base = TumourColour(static_cast<int>(t));
      for (const auto& [negz, f] : order) {
        const cv::Point tri[3] = {Fixed(im.px[m.F(f, 0)]), Fixed(im.px[m.F(f, 1)]), Fixed(im.px[m.F(f, 2)])};
        cv::fillConvexPoly(im.layer, tri, 3, base * shade[f], cv::LINE_8, 4);
      }
      tumour_roi |= Bounds(im.px, im.ok, size, 1);
    }
    Blend(frame, im.layer, tumour_roi, options_.tumour_alpha);
    // Rings, opaque and bold over everything: visible parts solid with a dark outline, hidden
    // parts dashed.
    std::vector<std::pair<cv::Point2f, const OverlayRing*>> labels;
    for (const ProjectedLoop& pl : options_.rings ? ProjectRings(camera_from_reference) : std::vector<ProjectedLoop>{}) {
      const cv::Scalar colour = TumourColour(scene_.rings[pl.ring].tumour);
      const int n = static_cast<int>(pl.px.size());
      // The port's name at the ring's topmost visible point, when rings of several ports show.
      int top = -1;
      for (int i = 0; i < n; ++i) {
        if (pl.visible[i] == 1 && (top < 0 || pl.px[i].y < pl.px[top].y)) top = i;
      }
      if (top >= 0) labels.emplace_back(pl.px[top], &scene_.rings[pl.ring]);
      const double th = options_.ring_thickness_px;
      for (int pass = 0; pass < 2; ++pass) {
        double dash = 0.0;
        for (int i = 0; i < n; ++i) {
          const int j = (i + 1) % n;
          if (pl.visible[i] == 2 || pl.visible[j] == 2) continue;
          const double len = cv::norm(pl.px[j] - pl.px[i]);
          if (len > 0.25 * std::max(size.width, size.height)) continue;  // a wrap through the view's edge
          const bool visible = pl.visible[i] && pl.visible[j];
          dash += len;
          if (visible) {
            Segment(frame, pl.px[i], pl.px[j], pass == 0 ? th + 2.0 : th, pass == 0 ? cv::Scalar(20, 20, 20) : colour);
          } else if (pass == 1 && std::fmod(dash, 14.0) < 8.0) {
            Segment(frame, pl.px[i], pl.px[j], std::max(1.0, th - 1.0), colour);
          }
        }
      }
    }
    bool several_ports = false;
    for (const auto& [at, ring] : labels) several_ports = several_ports || ring->port != labels.front().second->port;
    if (several_ports) {
      for (const auto& [at, ring] : labels) {
        const cv::Point p(static_cast<int>(at.x) + 4, static_cast<int>(at.y) - 6);
        cv::putText(*frame, ring->port, p, cv::FONT_HERSHEY_SIMPLEX, 0.8 * font_scale, cv::Scalar(20, 20, 20), text_thick + 2,
                    cv::LINE_8);
        cv::putText(*frame, ring->port, p, cv::FONT_HERSHEY_SIMPLEX, 0.8 * font_scale, TumourColour(ring->tumour), text_thick,
                    cv::LINE_AA);
      }
    }
  }
  // The status line.
  const int line_h = static_cast<int>(std::lround(28 * font_scale / 0.65));
  const int by = size.height - line_h / 2;
  const std::string s = status.confident ? status.text
                                         : "NO OVERLAY - " + (status.text.empty() ? std::string("tracking lost") : status.text);
  const double fs = status.confident ? font_scale : font_scale * 1.15;
  int base = 0;
  const cv::Size ts = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, fs, text_thick, &base);
  const cv::Rect box = cv::Rect(8, by - ts.height - 8, ts.width + 16, ts.height + base + 14) & cv::Rect(0, 0, size.width, size.height);
  if (status.confident) {
    cv::Mat roi = (*frame)(box);
    roi.convertTo(roi, -1, 0.4);  // darkened, the video still visible behind the text
    cv::putText(*frame, s, cv::Point(16, by), cv::FONT_HERSHEY_SIMPLEX, fs, cv::Scalar(90, 235, 90), text_thick, cv::LINE_AA);
  } else {
    cv::rectangle(*frame, box, cv::Scalar(0, 0, 170), cv::FILLED);
    cv::putText(*frame, s, cv::Point(16, by), cv::FONT_HERSHEY_SIMPLEX, fs, cv::Scalar(255, 255, 255), text_thick, cv::LINE_AA);
  }
}

OverlayRenderer::Legend OverlayRenderer::RenderLegend(const cv::Size& size) const {
  // Tumours with their margins and their rings' reachability, on a darkened box.
  const double font_scale = std::max(0.45, size.height / 1100.0);
  const int text_thick = size.height >= 600 ? 2 : 1;
  const int line_h = static_cast<int>(std::lround(28 * font_scale / 0.65));
  std::vector<std::pair<std::string, cv::Scalar>> lines;
  for (std::size_t t = 0; t < scene_.tumours.size(); ++t) {
    const OverlayTumour& tu = scene_.tumours[t];
    char margin[32];
    std::snprintf(margin, sizeof(margin), "%.0f", tu.margin_mm);
    std::string s = tu.name + "  margin " + margin + " mm";
    for (const OverlayRing& r : options_.rings ? scene_.rings : std::vector<OverlayRing>{}) {
      if (r.tumour != static_cast<int>(t) || (!options_.port.empty() && r.port != options_.port)) continue;
      if (r.ring.status == RingStatus::kOk) {
        s += "  | ring from " + r.port;
      } else if (r.ring.status == RingStatus::kBlocked) {
        s += "  | from " + r.port + ": path blocked";
      } else {
        s += "  | not reachable from " + r.port + (r.ring.status == RingStatus::kOffOrgan ? " (off organ)" : "");
      }
    }
    lines.emplace_back(s, TumourColour(static_cast<int>(t)));
  }
  // The last line explains the rings (or says they are off: tumour blending only); it has no swatch.
  lines.emplace_back(options_.rings ? "solid ring: cut line   dashed: behind the organ" : "tumour blending only (no rings)",
                     cv::Scalar(230, 230, 230));
  int width = 0;
  for (const auto& [s, c] : lines) {
    int base = 0;
    width = std::max(width, cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, font_scale, text_thick, &base).width);
  }
  Legend legend;
  legend.at = cv::Point(8, 8);
  const int swatch = line_h / 2;
  legend.image = cv::Mat(static_cast<int>(lines.size()) * line_h + 12, std::min(size.width - 16, width + swatch + 36), CV_8UC3,
                         cv::Scalar(25, 25, 25));
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const int y = static_cast<int>(i + 1) * line_h;
    int x = 10;
    if (i + 1 < lines.size()) {
      cv::rectangle(legend.image, cv::Rect(x, y - swatch - 2, swatch, swatch), lines[i].second, cv::FILLED);
      x += swatch + 10;
    }
    cv::putText(legend.image, lines[i].first, cv::Point(x, y), cv::FONT_HERSHEY_SIMPLEX, font_scale, lines[i].second,
                text_thick, cv::LINE_AA);
  }
  return legend;
}

void OverlayRenderer::Legend::Paste(cv::Mat* frame) const {
  const cv::Rect r = cv::Rect(at, image.size()) & cv::Rect(0, 0, frame->cols, frame->rows);
  if (r.area() <= 0) return;
  cv::Mat dst = (*frame)(r);
  cv::addWeighted(dst, 0.3, image(cv::Rect(0, 0, r.width, r.height)), 0.7, 0.0, dst);
}

}  // namespace resectar::guide
