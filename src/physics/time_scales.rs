//! Time scales of a sphere contact: the Rayleigh time that sets the time step, and the
//! Hertz contact duration. Pure formulas over material numbers (no config types), so the
//! config layer can check time steps without depending on the contact law.

/// Rayleigh time step of a sphere, s: T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766)
/// (EDEM's definition).
pub fn rayleigh_time(radius: f64, density: f64, shear_modulus: f64, poisson: f64) -> f64 {
    std::f64::consts::PI * radius * (density / shear_modulus).sqrt() / (0.1631 * poisson + 0.8766)
}

/// Hertz contact duration of an undamped impact, s:
/// t_c = 2.868 (m*^2 / (R* E*^2 v0))^(1/5) (Johnson, Contact Mechanics, 1985, eq. 11.24).
pub fn hertz_contact_time(m_eff: f64, r_eff: f64, e_star: f64, v0: f64) -> f64 {
    2.868 * (m_eff * m_eff / (r_eff * e_star * e_star * v0)).powf(0.2)
}
