// The tick's pinocchio pass, compiled against pinocchio's headers: hqp_hybrid._dynamics.
//
// From Python the state of a tick took seven pinocchio calls (forward kinematics with q̈ = 0,
// the tool frame's placement, the joint Jacobians, the frame Jacobian and classical
// acceleration, CRBA, the bias torque), each through Boost.Python and eigenpy, plus the copies
// out of pinocchio's buffers and a compiled call for the Cholesky factor and the twist. Here it
// is one call. pinocchio's Python Model cannot be handed to another extension, so the model is
// rebuilt from its description (hqp_hybrid.state.model_description): each joint's type, axis,
// parent, placement, inertia and armature, the gravity and the tool frame. Only the joint types
// of the supported arms are rebuilt (revolute and prismatic about a frame axis or any axis);
// the Python side keeps pinocchio's own calls for any other model. pinocchio's templates are
// instantiated here from its headers (the libpinocchio wheel), with the same algorithms in the
// same order as the Python pass.
#include "numpy_views.hpp"

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include <Eigen/Dense>

#include <cstdint>
#include <string>

namespace nb = nanobind;
namespace nv = numpy_views;
namespace pin = pinocchio;
using Eigen::Index;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using nb::handle;

namespace {

// The joint types rebuilt (hqp_hybrid.state.JOINT_CODES gives the same numbers).
enum JointCode : std::int64_t {
  kRX = 0, kRY = 1, kRZ = 2, kRevoluteAxis = 3, kPX = 4, kPY = 5, kPZ = 6, kPrismaticAxis = 7
};

pin::JointIndex add_joint(pin::Model& model, std::int64_t code, const Eigen::Vector3d& axis,
                          pin::JointIndex parent, const pin::SE3& placement,
                          const std::string& name) {
  switch (code) {
    case kRX: return model.addJoint(parent, pin::JointModelRX(), placement, name);
    case kRY: return model.addJoint(parent, pin::JointModelRY(), placement, name);
    case kRZ: return model.addJoint(parent, pin::JointModelRZ(), placement, name);
    case kRevoluteAxis:
      return model.addJoint(parent, pin::JointModelRevoluteUnaligned(axis), placement, name);
    case kPX: return model.addJoint(parent, pin::JointModelPX(), placement, name);
    case kPY: return model.addJoint(parent, pin::JointModelPY(), placement, name);
    case kPZ: return model.addJoint(parent, pin::JointModelPZ(), placement, name);
    case kPrismaticAxis:
      return model.addJoint(parent, pin::JointModelPrismaticUnaligned(axis), placement, name);
    default: throw nb::value_error(("joint_types: unknown code " + std::to_string(code)).c_str());
  }
}

// A placement given as its 4 × 4 homogeneous matrix.
template <class Block>
pin::SE3 se3_of(const Block& T) {
  return pin::SE3(Eigen::Matrix3d(T.topLeftCorner(3, 3)), Eigen::Vector3d(T.topRightCorner(3, 1)));
}

class Dynamics {
 public:
  // joint_types (k,) int64, axes (k, 3), parents (k,) int64 (0: the world, i: the i-th joint
  // given, from 1), placements (k, 4, 4) as (k·4, 4) rows, masses (k,), levers (k, 3), inertias
  // (k·3, 3) rows, armature (nv,), gravity (3,), tool_joint (1..k), tool_placement (4, 4), m (3
  // or 6: the task's rows of J and J̇q̇).
  Dynamics(handle joint_types, handle axes, handle parents, handle placements, handle masses,
           handle levers, handle inertias, handle armature, handle gravity,
           std::int64_t tool_joint, handle tool_placement, std::int64_t m) {
    const auto [codes, k] = nv::typed_vector<std::int64_t>(joint_types, NPY_INT64, "joint_types");
    const auto [parent_of, kp] = nv::typed_vector<std::int64_t>(parents, NPY_INT64, "parents");
    if (kp != k) throw nb::value_error("parents must have one entry per joint");
    const auto ax = nv::matrix(axes, k, 3, "axes");
    const auto T = nv::matrix(placements, 4 * k, 4, "placements");
    const auto mass = nv::vector(masses, k, "masses");
    const auto lever = nv::matrix(levers, k, 3, "levers");
    const auto I = nv::matrix(inertias, 3 * k, 3, "inertias");
    for (Index i = 0; i < k; ++i) {
      const std::int64_t parent = parent_of[i];
      if (parent < 0 || parent > i) throw nb::value_error("parents: each joint's parent precedes it");
      const pin::SE3 placement = se3_of(T.middleRows(4 * i, 4));
      const Eigen::Vector3d axis = ax.row(i).transpose();
      const pin::JointIndex j = add_joint(model_, codes[i], axis,
                                          static_cast<pin::JointIndex>(parent), placement,
                                          "joint" + std::to_string(i + 1));
      const Eigen::Matrix3d inertia = I.middleRows(3 * i, 3);
      model_.appendBodyToJoint(
          j, pin::Inertia(mass[i], Eigen::Vector3d(lever.row(i).transpose()), inertia),
          pin::SE3::Identity());
    }
    model_.armature = nv::vector(armature, model_.nv, "armature");
    model_.gravity.linear(Eigen::Vector3d(nv::vector(gravity, 3, "gravity")));
    if (tool_joint < 1 || tool_joint > k) throw nb::value_error("tool_joint must name a joint");
    fid_ = model_.addFrame(pin::Frame("tool", static_cast<pin::JointIndex>(tool_joint), 0,
                                      se3_of(nv::matrix(tool_placement, 4, 4, "tool_placement")),
                                      pin::OP_FRAME));
    if (m != 3 && m != 6) throw nb::value_error("m must be 3 or 6");
    m_ = static_cast<Index>(m);
    data_ = pin::Data(model_);
    zero_ = Vec::Zero(model_.nv);
    J6_ = Mat::Zero(6, model_.nv);
  }

  Index nv() const { return model_.nv; }

  // (M, U, J q̇, h, x, R, J, J̇q̇) of the state (q, q̇): the arrays of hqp_hybrid.RobotState,
  // in the order of StateComputer.compute's pinocchio calls.
  nb::tuple state(handle q_, handle v_) {
    const Index n = model_.nv;
    const Vec q = nv::vector(q_, model_.nq, "q");
    const Vec v = nv::vector(v_, n, "v");
    pin::forwardKinematics(model_, data_, q, v, zero_);
    const pin::SE3& pose = pin::updateFramePlacement(model_, data_, fid_);
    pin::computeJointJacobians(model_, data_);
    J6_.setZero();
    pin::getFrameJacobian(model_, data_, fid_, pin::LOCAL_WORLD_ALIGNED, J6_);
    const pin::Motion acc =
        pin::getFrameClassicalAcceleration(model_, data_, fid_, pin::LOCAL_WORLD_ALIGNED);
    auto [x_obj, x] = nv::new_vector(3);
    x = pose.translation();
    auto [R_obj, R] = nv::new_matrix(3, 3);
    R = pose.rotation();
    auto [J_obj, J] = nv::new_matrix(m_, n);
    J = J6_.topRows(m_);
    auto [dJv_obj, dJv] = nv::new_vector(m_);
    dJv = acc.toVector().head(m_);
    pin::crba(model_, data_, q);
    auto [M_obj, M] = nv::new_matrix(n, n);
    M = data_.M.selfadjointView<Eigen::Upper>();
    const Vec& nle = pin::nonLinearEffects(model_, data_, q, v);
    auto [h_obj, h] = nv::new_vector(n);
    h = nle;
    auto [twist_obj, twist] = nv::new_vector(m_);
    twist.noalias() = J * v;
    const nb::object U_obj = nv::upper_cholesky(M);
    return nb::make_tuple(M_obj, U_obj, twist_obj, h_obj, x_obj, R_obj, J_obj, dJv_obj);
  }

  // g(q), a new array (N·m).
  nb::object gravity(handle q_) {
    const Vec q = nv::vector(q_, model_.nq, "q");
    auto [g_obj, g] = nv::new_vector(model_.nv);
    g = pin::computeGeneralizedGravity(model_, data_, q);
    return g_obj;
  }

  // ∂g/∂q at q, a new array (N·m/rad): pinocchio's computeGeneralizedGravityDerivatives, which
  // makes its own pass.
  nb::object gravity_derivatives(handle q_) {
    const Vec q = nv::vector(q_, model_.nq, "q");
    auto [dg_obj, dg] = nv::new_matrix(model_.nv, model_.nv);
    Mat out = Mat::Zero(model_.nv, model_.nv);
    pin::computeGeneralizedGravityDerivatives(model_, data_, q, out);
    dg = out;
    return dg_obj;
  }

 private:
  pin::Model model_;
  pin::Data data_;
  pin::FrameIndex fid_ = 0;
  Index m_ = 6;
  Vec zero_;
  Mat J6_;
};

}  // namespace

NB_MODULE(_dynamics, mod) {
  nv::import_numpy();
  mod.doc() = "The tick's pinocchio pass in one call (see hqp_hybrid.state).";
  nb::class_<Dynamics>(mod, "Dynamics",
                       "A pinocchio model rebuilt from its description, with its own data.")
      .def(nb::init<handle, handle, handle, handle, handle, handle, handle, handle, handle,
                    std::int64_t, handle, std::int64_t>(),
           nb::arg("joint_types"), nb::arg("axes"), nb::arg("parents"), nb::arg("placements"),
           nb::arg("masses"), nb::arg("levers"), nb::arg("inertias"), nb::arg("armature"),
           nb::arg("gravity"), nb::arg("tool_joint"), nb::arg("tool_placement"), nb::arg("m"))
      .def_prop_ro("nv", &Dynamics::nv, "Joint velocities.")
      .def("state", &Dynamics::state, nb::arg("q"), nb::arg("v"),
           "(M, U (read-only) or None, J v, h, x, R, J, dJv) of the state (q, v).")
      .def("gravity", &Dynamics::gravity, nb::arg("q"), "g(q), a new array.")
      .def("gravity_derivatives", &Dynamics::gravity_derivatives, nb::arg("q"),
           "dg/dq at q, a new array.");
}
