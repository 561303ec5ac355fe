// The model library a fake FCI peer (fake_fci.hpp) hands libfranka's loadModel(): every symbol of libfranka's
// libfcimodels.h, for a toy arm whose first six joints are the end effector's x, y, z and rotation vector (so the
// zero Jacobian at the end effector is [I6 | 0]) with no Coriolis or gravity terms. Not a Panda; a plant simple
// enough that a test knows where the bridge's impedance must take it.
#include <algorithm>

#include "libfcimodels.h"  // libfranka's own declarations: a symbol of another signature does not compile

extern "C" {

void Ji_J_J1(double b_Ji_J_J1[42]) {
  std::fill(b_Ji_J_J1, b_Ji_J_J1 + 42, 0.0);
}

void Ji_J_J2(const double q[7], double b_Ji_J_J2[42]) {
  (void)q;
  std::fill(b_Ji_J_J2, b_Ji_J_J2 + 42, 0.0);
}

void Ji_J_J3(const double q[7], double b_Ji_J_J3[42]) {
  (void)q;
  std::fill(b_Ji_J_J3, b_Ji_J_J3 + 42, 0.0);
}

void Ji_J_J4(const double q[7], double b_Ji_J_J4[42]) {
  (void)q;
  std::fill(b_Ji_J_J4, b_Ji_J_J4 + 42, 0.0);
}

void Ji_J_J5(const double q[7], double b_Ji_J_J5[42]) {
  (void)q;
  std::fill(b_Ji_J_J5, b_Ji_J_J5 + 42, 0.0);
}

void Ji_J_J6(const double q[7], double b_Ji_J_J6[42]) {
  (void)q;
  std::fill(b_Ji_J_J6, b_Ji_J_J6 + 42, 0.0);
}

void Ji_J_J7(const double q[7], double b_Ji_J_J7[42]) {
  (void)q;
  std::fill(b_Ji_J_J7, b_Ji_J_J7 + 42, 0.0);
}

void Ji_J_J8(const double q[7], double b_Ji_J_J8[42]) {
  (void)q;
  std::fill(b_Ji_J_J8, b_Ji_J_J8 + 42, 0.0);
}

void Ji_J_J9(const double q[7], const double F_T_EE[16], double b_Ji_J_J9[42]) {
  (void)q;
  (void)F_T_EE;
  std::fill(b_Ji_J_J9, b_Ji_J_J9 + 42, 0.0);
}

void M_NE(const double q[7], const double I_load[9], double m_load, const double F_x_Cload[3], double M_NE[49]) {
  (void)q;
  (void)I_load;
  (void)m_load;
  (void)F_x_Cload;
  std::fill(M_NE, M_NE + 49, 0.0);
}

void O_J_J1(double b_O_J_J1[42]) {
  std::fill(b_O_J_J1, b_O_J_J1 + 42, 0.0);
}

void O_J_J2(const double q[7], double b_O_J_J2[42]) {
  (void)q;
  std::fill(b_O_J_J2, b_O_J_J2 + 42, 0.0);
}

void O_J_J3(const double q[7], double b_O_J_J3[42]) {
  (void)q;
  std::fill(b_O_J_J3, b_O_J_J3 + 42, 0.0);
}

void O_J_J4(const double q[7], double b_O_J_J4[42]) {
  (void)q;
  std::fill(b_O_J_J4, b_O_J_J4 + 42, 0.0);
}

void O_J_J5(const double q[7], double b_O_J_J5[42]) {
  (void)q;
  std::fill(b_O_J_J5, b_O_J_J5 + 42, 0.0);
}

void O_J_J6(const double q[7], double b_O_J_J6[42]) {
  (void)q;
  std::fill(b_O_J_J6, b_O_J_J6 + 42, 0.0);
}

void O_J_J7(const double q[7], double b_O_J_J7[42]) {
  (void)q;
  std::fill(b_O_J_J7, b_O_J_J7 + 42, 0.0);
}

void O_J_J8(const double q[7], double b_O_J_J8[42]) {
  (void)q;
  std::fill(b_O_J_J8, b_O_J_J8 + 42, 0.0);
}

void O_J_J9(const double q[7], const double F_T_EE[16], double b_O_J_J9[42]) {
  (void)q;
  (void)F_T_EE;
  std::fill(b_O_J_J9, b_O_J_J9 + 42, 0.0);
  for (int i = 0; i < 6; ++i) b_O_J_J9[i * 6 + i] = 1.0;  // column-major 6x7
}

void O_T_J1(const double q[7], double b_O_T_J1[16]) {
  (void)q;
  std::fill(b_O_T_J1, b_O_T_J1 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J1[i * 4 + i] = 1.0;
}

void O_T_J2(const double q[7], double b_O_T_J2[16]) {
  (void)q;
  std::fill(b_O_T_J2, b_O_T_J2 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J2[i * 4 + i] = 1.0;
}

void O_T_J3(const double q[7], double b_O_T_J3[16]) {
  (void)q;
  std::fill(b_O_T_J3, b_O_T_J3 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J3[i * 4 + i] = 1.0;
}

void O_T_J4(const double q[7], double b_O_T_J4[16]) {
  (void)q;
  std::fill(b_O_T_J4, b_O_T_J4 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J4[i * 4 + i] = 1.0;
}

void O_T_J5(const double q[7], double b_O_T_J5[16]) {
  (void)q;
  std::fill(b_O_T_J5, b_O_T_J5 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J5[i * 4 + i] = 1.0;
}

void O_T_J6(const double q[7], double b_O_T_J6[16]) {
  (void)q;
  std::fill(b_O_T_J6, b_O_T_J6 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J6[i * 4 + i] = 1.0;
}

void O_T_J7(const double q[7], double b_O_T_J7[16]) {
  (void)q;
  std::fill(b_O_T_J7, b_O_T_J7 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J7[i * 4 + i] = 1.0;
}

void O_T_J8(const double q[7], double b_O_T_J8[16]) {
  (void)q;
  std::fill(b_O_T_J8, b_O_T_J8 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J8[i * 4 + i] = 1.0;
}

void O_T_J9(const double q[7], const double F_T_EE[16], double b_O_T_J9[16]) {
  (void)q;
  (void)F_T_EE;
  std::fill(b_O_T_J9, b_O_T_J9 + 16, 0.0);
  for (int i = 0; i < 4; ++i) b_O_T_J9[i * 4 + i] = 1.0;
}

void c_NE(const double q[7], const double dq[7], const double I_load[9], double m_load, const double F_x_Cload[3], double c_NE[7]) {
  (void)q;
  (void)dq;
  (void)I_load;
  (void)m_load;
  (void)F_x_Cload;
  std::fill(c_NE, c_NE + 7, 0.0);
}

void g_NE(const double q[7], const double g_earth[3], double m_load, const double F_x_Cload[3], double g_NE[7]) {
  (void)q;
  (void)g_earth;
  (void)m_load;
  (void)F_x_Cload;
  std::fill(g_NE, g_NE + 7, 0.0);
}

}  // extern "C"
