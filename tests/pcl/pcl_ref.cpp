// pcl_ref: runs PCL 1.13's filters and global descriptors (Debian's shared libraries) on a cloud given as
// a file, so the tests and benchmarks can compare our Python implementations with PCL and time PCL.
// Built and driven by tests/pcl/__init__.py; see there for the Python side.
//
// Protocol
//   pcl_ref <stage> key=value ...
//   stage: sor | voxel | normals | vfh | esf | pipeline
//   keys (all stages): in=<file>  out=<dir>  repeat=<int, default 1>
//     in:  the cloud, N*3 little-endian float32 (x y z per point, metres); N = size / 12
//     out: a directory; each output is written there as <name>.f32 (raw little-endian float32)
//   sor:      k=<mean_k>  std_mul=<float>                       -> sor.f32 (M,3)
//   voxel:    leaf=<float>                                      -> voxel.f32 (V,3)
//   normals:  radius=<float>  vp=<x,y,z>                        -> normals.f32 (N,3), curvature.f32 (N,)
//   vfh:      radius vp  [normals=<file, N*3 float32>]          -> vfh.f32 (308,)
//   esf:      [seed=<uint>]                                     -> esf.f32 (640,)
//   pipeline: k std_mul leaf radius vp [seed]                   -> sor voxel demean normals curvature vfh esf
// On success it prints one line of JSON on stdout and exits 0:
//   {"ok":true,"stage":"vfh","n_in":1500,"outputs":{"vfh":[308]},"ms":{"normals":[...],"vfh":[...],...},
//    "info":{...}}
// "outputs" maps each written file (without .f32) to its shape; "ms" maps each timed part to its times in
// milliseconds, one per repetition (std::chrono::steady_clock around the PCL calls only; one thread).
// On error it prints {"ok":false,"error":"..."} and exits 2.
//
// What each stage does (PCL 1.13 semantics; the reasons are in tests/pcl/__init__.py):
//   sor      pcl::StatisticalOutlierRemoval<PointXYZ>, setMeanK(k), setStddevMulThresh(std_mul).
//   voxel    pcl::VoxelGrid<PointXYZ>, setLeafSize(leaf, leaf, leaf); defaults otherwise.
//   normals  pcl::NormalEstimation<PointXYZ, Normal>, a pcl::search::KdTree (sorted, as in PCL's tutorial),
//            setRadiusSearch(radius), setViewPoint(vp). NaN where PCL gives NaN (fewer than 3 neighbours).
//   vfh      pcl::VFHEstimation<PointXYZ, Normal, VFHSignature308>, defaults, setViewPoint(vp), a KdTree.
//            Without normals= the normals are estimated as in "normals" and timed as part "normals";
//            points whose normal is not finite are then removed (part "nan_filter"), because PCL's VFH
//            bins every normal it is given (a NaN normal is undefined behaviour in its viewpoint histogram).
//            Part "total" is the sum of the parts. info.kept = points left for VFH.
//   esf      pcl::ESFEstimation<PointXYZ, ESFSignature640>, defaults. PCL seeds std::rand with
//            srand(time(nullptr)) inside every compute; this program defines time() itself (it interposes
//            on libc's, the executable comes first in the dynamic symbol lookup) so that with seed=S
//            PCL's own srand call becomes srand(S): same seed, same histogram. Without seed it is the
//            wall clock in seconds, as in PCL. info.time_calls counts PCL's calls, to prove the hook works.
//   pipeline sor -> voxel -> zero-mean (compute3DCentroid + demeanPointCloud) -> normals -> VFH and ESF
//            (both on the zero-mean cloud); per-stage times, each stage fed the previous stage's output
//            of the same repetition.

#include <pcl/features/esf.h>
#include <pcl/features/normal_3d.h>
#include <pcl/features/vfh.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/common/centroid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

// ---- the ESF seed hook ---------------------------------------------------------------------------------
static bool g_fixed_time = false;
static time_t g_fixed_value = 0;
static long g_time_calls = 0;

extern "C" time_t time(time_t* out) noexcept
{
  ++g_time_calls;
  time_t value = g_fixed_value;
  if (!g_fixed_time)
  {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    value = ts.tv_sec;
  }
  if (out)
    *out = value;
  return value;
}

// ---- small helpers -------------------------------------------------------------------------------------
using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using Normals = pcl::PointCloud<pcl::Normal>;
using Clock = std::chrono::steady_clock;

struct Args
{
  std::map<std::string, std::string> kv;
  bool has(const std::string& k) const { return kv.count(k) != 0; }
  std::string str(const std::string& k) const
  {
    auto it = kv.find(k);
    if (it == kv.end())
      throw std::runtime_error("missing argument " + k + "=");
    return it->second;
  }
  double num(const std::string& k) const { return std::stod(str(k)); }
  double num(const std::string& k, double dflt) const { return has(k) ? num(k) : dflt; }
  Eigen::Vector3f vec3(const std::string& k) const
  {
    std::stringstream ss(str(k));
    std::string part;
    std::vector<float> v;
    while (std::getline(ss, part, ','))
      v.push_back(std::stof(part));
    if (v.size() != 3)
      throw std::runtime_error(k + "= needs three comma-separated numbers");
    return {v[0], v[1], v[2]};
  }
};

static std::vector<float> read_floats(const std::string& path)
{
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f)
    throw std::runtime_error("cannot read " + path);
  const auto size = static_cast<std::size_t>(f.tellg());
  if (size % 12 != 0)
    throw std::runtime_error(path + ": size is not a multiple of 12 bytes (N*3 float32)");
  std::vector<float> data(size / 4);
  f.seekg(0);
  f.read(reinterpret_cast<char*>(data.data()), static_cast<std::streamsize>(size));
  return data;
}

static Cloud::Ptr make_cloud(const std::vector<float>& xyz)
{
  Cloud::Ptr cloud(new Cloud);
  const std::size_t n = xyz.size() / 3;
  cloud->resize(n);
  cloud->width = static_cast<std::uint32_t>(n);
  cloud->height = 1;
  cloud->is_dense = true;
  for (std::size_t i = 0; i < n; ++i)
  {
    auto& p = (*cloud)[i];
    p.x = xyz[3 * i];
    p.y = xyz[3 * i + 1];
    p.z = xyz[3 * i + 2];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
      cloud->is_dense = false;
  }
  return cloud;
}

static double ms_since(Clock::time_point t0)
{
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

struct Result
{
  std::string out_dir;
  std::vector<std::pair<std::string, std::vector<std::size_t>>> outputs;
  std::map<std::string, std::vector<double>> ms;
  std::map<std::string, double> info;

  void write(const std::string& name, const std::vector<float>& data, std::vector<std::size_t> shape)
  {
    const std::string path = out_dir + "/" + name + ".f32";
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size() * 4));
    if (!f)
      throw std::runtime_error("cannot write " + path);
    for (auto& o : outputs)
      if (o.first == name)
      {
        o.second = shape;
        return;
      }
    outputs.emplace_back(name, shape);
  }
  void write_cloud(const std::string& name, const Cloud& c)
  {
    std::vector<float> v;
    v.reserve(c.size() * 3);
    for (const auto& p : c)
    {
      v.push_back(p.x);
      v.push_back(p.y);
      v.push_back(p.z);
    }
    write(name, v, {c.size(), 3});
  }
  void write_normals(const Normals& n)
  {
    std::vector<float> v, curv;
    for (const auto& p : n)
    {
      v.push_back(p.normal_x);
      v.push_back(p.normal_y);
      v.push_back(p.normal_z);
      curv.push_back(p.curvature);
    }
    write("normals", v, {n.size(), 3});
    write("curvature", curv, {n.size()});
  }
};

// ---- the PCL calls -------------------------------------------------------------------------------------
static Cloud::Ptr run_sor(const Cloud::ConstPtr& in, int k, double std_mul)
{
  Cloud::Ptr out(new Cloud);
  pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
  sor.setInputCloud(in);
  sor.setMeanK(k);
  sor.setStddevMulThresh(std_mul);
  sor.filter(*out);
  return out;
}

static Cloud::Ptr run_voxel(const Cloud::ConstPtr& in, float leaf)
{
  Cloud::Ptr out(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> vg;
  vg.setInputCloud(in);
  vg.setLeafSize(leaf, leaf, leaf);
  vg.filter(*out);
  return out;
}

static Normals::Ptr run_normals(const Cloud::ConstPtr& in, double radius, const Eigen::Vector3f& vp,
                                const pcl::search::KdTree<pcl::PointXYZ>::Ptr& tree)
{
  Normals::Ptr out(new Normals);
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(in);
  ne.setSearchMethod(tree);
  ne.setRadiusSearch(radius);
  ne.setViewPoint(vp[0], vp[1], vp[2]);
  ne.compute(*out);
  return out;
}

// Keeps the points whose normal is finite; returns the input itself when all are.
static void drop_nan_normals(const Cloud::ConstPtr& cloud, const Normals::ConstPtr& normals,
                             Cloud::ConstPtr& cloud_out, Normals::ConstPtr& normals_out)
{
  std::vector<std::size_t> keep;
  keep.reserve(normals->size());
  for (std::size_t i = 0; i < normals->size(); ++i)
  {
    const auto& n = (*normals)[i];
    if (std::isfinite(n.normal_x) && std::isfinite(n.normal_y) && std::isfinite(n.normal_z))
      keep.push_back(i);
  }
  if (keep.size() == normals->size())
  {
    cloud_out = cloud;
    normals_out = normals;
    return;
  }
  Cloud::Ptr c(new Cloud);
  Normals::Ptr n(new Normals);
  c->reserve(keep.size());
  n->reserve(keep.size());
  for (auto i : keep)
  {
    c->push_back((*cloud)[i]);
    n->push_back((*normals)[i]);
  }
  cloud_out = c;
  normals_out = n;
}

static std::vector<float> run_vfh(const Cloud::ConstPtr& cloud, const Normals::ConstPtr& normals,
                                  const Eigen::Vector3f& vp, const pcl::search::KdTree<pcl::PointXYZ>::Ptr& tree)
{
  pcl::PointCloud<pcl::VFHSignature308> out;
  pcl::VFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::VFHSignature308> vfh;
  vfh.setInputCloud(cloud);
  vfh.setInputNormals(normals);
  vfh.setSearchMethod(tree);
  vfh.setViewPoint(vp[0], vp[1], vp[2]);
  vfh.compute(out);
  if (out.size() != 1)
    throw std::runtime_error("VFHEstimation returned no signature (fewer than 2 points with a finite normal?)");
  return std::vector<float>(out[0].histogram, out[0].histogram + 308);
}

static std::vector<float> run_esf(const Cloud::ConstPtr& cloud)
{
  pcl::PointCloud<pcl::ESFSignature640> out;
  pcl::ESFEstimation<pcl::PointXYZ, pcl::ESFSignature640> esf;
  esf.setInputCloud(cloud);
  esf.compute(out);
  if (out.size() != 1)
    throw std::runtime_error("ESFEstimation returned no signature");
  return std::vector<float>(out[0].histogram, out[0].histogram + 640);
}

// Everything of "vfh" after the cloud is known: normals (unless given), NaN filter, VFH.
static std::vector<float> timed_vfh(Result& r, const Cloud::ConstPtr& cloud, const Normals::ConstPtr& given,
                                    double radius, const Eigen::Vector3f& vp, Normals::Ptr* estimated)
{
  double total = 0;
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  Normals::ConstPtr normals = given;
  if (!given)
  {
    auto t0 = Clock::now();
    Normals::Ptr n = run_normals(cloud, radius, vp, tree);
    double t = ms_since(t0);
    r.ms["normals"].push_back(t);
    total += t;
    normals = n;
    if (estimated)
      *estimated = n;
  }
  auto t0 = Clock::now();
  Cloud::ConstPtr kept_cloud;
  Normals::ConstPtr kept_normals;
  drop_nan_normals(cloud, normals, kept_cloud, kept_normals);
  double t = ms_since(t0);
  r.ms["nan_filter"].push_back(t);
  total += t;
  r.info["kept"] = static_cast<double>(kept_cloud->size());
  // A fresh tree when the cloud changed (the normals' tree still serves when nothing was dropped).
  if (kept_cloud != cloud)
    tree.reset(new pcl::search::KdTree<pcl::PointXYZ>);
  t0 = Clock::now();
  std::vector<float> hist = run_vfh(kept_cloud, kept_normals, vp, tree);
  t = ms_since(t0);
  r.ms["vfh"].push_back(t);
  total += t;
  r.ms["total"].push_back(total);
  return hist;
}

static std::vector<float> timed_esf(Result& r, const Cloud::ConstPtr& cloud, const Args& a)
{
  g_fixed_time = a.has("seed");
  if (g_fixed_time)
    g_fixed_value = static_cast<time_t>(std::stoul(a.str("seed")));
  const long calls_before = g_time_calls;
  auto t0 = Clock::now();
  std::vector<float> hist = run_esf(cloud);
  r.ms["esf"].push_back(ms_since(t0));
  g_fixed_time = false;
  r.info["time_calls"] = static_cast<double>(g_time_calls - calls_before);
  if (a.has("seed") && g_time_calls == calls_before)
    throw std::runtime_error("the ESF seed hook did not see PCL's time() call; seed= would have no effect");
  return hist;
}

static void run_stage(const std::string& stage, const Args& a, Result& r)
{
  const Cloud::ConstPtr in = make_cloud(read_floats(a.str("in")));
  r.info["n_in"] = static_cast<double>(in->size());
  const int repeat = std::max(1, static_cast<int>(a.num("repeat", 1)));
  for (int rep = 0; rep < repeat; ++rep)
  {
    const bool last = rep == repeat - 1;
    if (stage == "sor")
    {
      auto t0 = Clock::now();
      Cloud::Ptr out = run_sor(in, static_cast<int>(a.num("k")), a.num("std_mul"));
      r.ms["sor"].push_back(ms_since(t0));
      if (last)
        r.write_cloud("sor", *out);
    }
    else if (stage == "voxel")
    {
      auto t0 = Clock::now();
      Cloud::Ptr out = run_voxel(in, static_cast<float>(a.num("leaf")));
      r.ms["voxel"].push_back(ms_since(t0));
      if (last)
        r.write_cloud("voxel", *out);
    }
    else if (stage == "normals")
    {
      pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
      auto t0 = Clock::now();
      Normals::Ptr out = run_normals(in, a.num("radius"), a.vec3("vp"), tree);
      r.ms["normals"].push_back(ms_since(t0));
      if (last)
        r.write_normals(*out);
    }
    else if (stage == "vfh")
    {
      Normals::Ptr given;
      if (a.has("normals"))
      {
        const std::vector<float> nv = read_floats(a.str("normals"));
        if (nv.size() != in->size() * 3)
          throw std::runtime_error("normals= must hold one normal per point");
        given.reset(new Normals);
        given->resize(in->size());
        for (std::size_t i = 0; i < in->size(); ++i)
        {
          auto& n = (*given)[i];
          n.normal_x = nv[3 * i];
          n.normal_y = nv[3 * i + 1];
          n.normal_z = nv[3 * i + 2];
          n.curvature = 0;
        }
      }
      std::vector<float> hist = timed_vfh(r, in, given, a.num("radius", 0.03), a.vec3("vp"), nullptr);
      if (last)
        r.write("vfh", hist, {308});
    }
    else if (stage == "esf")
    {
      std::vector<float> hist = timed_esf(r, in, a);
      if (last)
        r.write("esf", hist, {640});
    }
    else if (stage == "pipeline")
    {
      auto t0 = Clock::now();
      Cloud::Ptr sor = run_sor(in, static_cast<int>(a.num("k")), a.num("std_mul"));
      r.ms["sor"].push_back(ms_since(t0));
      t0 = Clock::now();
      Cloud::Ptr vox = run_voxel(sor, static_cast<float>(a.num("leaf")));
      r.ms["voxel"].push_back(ms_since(t0));
      t0 = Clock::now();
      Eigen::Vector4f centroid;
      pcl::compute3DCentroid(*vox, centroid);
      Cloud::Ptr demeaned(new Cloud);
      pcl::demeanPointCloud(*vox, centroid, *demeaned);
      r.ms["demean"].push_back(ms_since(t0));
      Normals::Ptr normals;
      std::vector<float> vfh = timed_vfh(r, demeaned, nullptr, a.num("radius"), a.vec3("vp"), &normals);
      std::vector<float> esf = timed_esf(r, demeaned, a);
      if (last)
      {
        r.write_cloud("sor", *sor);
        r.write_cloud("voxel", *vox);
        r.write_cloud("demean", *demeaned);
        r.write_normals(*normals);
        r.write("vfh", vfh, {308});
        r.write("esf", esf, {640});
        r.info["centroid_x"] = centroid[0];
        r.info["centroid_y"] = centroid[1];
        r.info["centroid_z"] = centroid[2];
      }
    }
    else
      throw std::runtime_error("unknown stage " + stage + " (sor, voxel, normals, vfh, esf, pipeline)");
  }
}

static std::string json_escape(const std::string& s)
{
  std::string o;
  for (char c : s)
  {
    if (c == '"' || c == '\\')
      o += '\\';
    if (static_cast<unsigned char>(c) < 0x20)
      c = ' ';
    o += c;
  }
  return o;
}

int main(int argc, char** argv)
{
  try
  {
    if (argc < 2)
      throw std::runtime_error("usage: pcl_ref <stage> in=<file> out=<dir> [key=value ...]");
    Args a;
    for (int i = 2; i < argc; ++i)
    {
      std::string s = argv[i];
      auto eq = s.find('=');
      if (eq == std::string::npos)
        throw std::runtime_error("argument without '=': " + s);
      a.kv[s.substr(0, eq)] = s.substr(eq + 1);
    }
    const std::string stage = argv[1];
    Result r;
    r.out_dir = a.str("out");
    run_stage(stage, a, r);

    std::ostringstream js;
    js.precision(17);
    js << "{\"ok\":true,\"stage\":\"" << json_escape(stage) << "\",\"outputs\":{";
    for (std::size_t i = 0; i < r.outputs.size(); ++i)
    {
      js << (i ? "," : "") << "\"" << r.outputs[i].first << "\":[";
      for (std::size_t j = 0; j < r.outputs[i].second.size(); ++j)
        js << (j ? "," : "") << r.outputs[i].second[j];
      js << "]";
    }
    js << "},\"ms\":{";
    bool first = true;
    for (const auto& m : r.ms)
    {
      js << (first ? "" : ",") << "\"" << m.first << "\":[";
      for (std::size_t j = 0; j < m.second.size(); ++j)
        js << (j ? "," : "") << m.second[j];
      js << "]";
      first = false;
    }
    js << "},\"info\":{";
    first = true;
    for (const auto& m : r.info)
    {
      js << (first ? "" : ",") << "\"" << m.first << "\":" << m.second;
      first = false;
    }
    js << "}}";
    std::printf("%s\n", js.str().c_str());
    return 0;
  }
  catch (const std::exception& e)
  {
    std::printf("{\"ok\":false,\"error\":\"%s\"}\n", json_escape(e.what()).c_str());
    return 2;
  }
}
