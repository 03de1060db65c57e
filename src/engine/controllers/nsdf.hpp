// The NSDF of eqs. (7)-(17), ζ = K y / ((a + y)(b - y)), and its partial derivatives in closed
// form (udetask/controllers/nsdf.py derives them).
#pragma once

namespace udetask {

struct NSDF {
  double zeta, zeta_y, zeta_t, zeta_yy, zeta_yt, zeta_tt;
};

inline NSDF nsdf_scalar(double K, double y, double a, double a_dot, double a_ddot, double b,
                        double b_dot, double b_ddot) {
  const double u = a + y, w = b - y;
  const double uw = u * w, uw2 = uw * uw;
  const double P = a * b + y * y;
  const double Ky = K * y;
  NSDF r;
  r.zeta = Ky / uw;
  r.zeta_y = K * P / uw2;                                   // μ1, eq. (12)
  const double f_a = -Ky / (u * uw), f_b = -Ky / (w * uw);
  r.zeta_t = f_a * a_dot + f_b * b_dot;                     // ∂ζ/∂t (eq. 13 up to its sign)
  r.zeta_yy = 2.0 * K * (y * uw + P * (u - w)) / (uw2 * uw);
  const double f_ya = K * (b * u - 2.0 * P) / (uw2 * u);
  const double f_yb = K * (a * w - 2.0 * P) / (uw2 * w);
  r.zeta_yt = f_ya * a_dot + f_yb * b_dot;
  const double f_aa = 2.0 * Ky / (u * u * uw), f_bb = 2.0 * Ky / (w * w * uw), f_ab = Ky / uw2;
  r.zeta_tt = (f_aa * a_dot * a_dot + 2.0 * f_ab * a_dot * b_dot + f_bb * b_dot * b_dot +
               f_a * a_ddot + f_b * b_ddot);
  return r;
}

}  // namespace udetask
