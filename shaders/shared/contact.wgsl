// Shared: the contact law, a line-by-line translation of hertz_mindlin() in
// src/physics/contact.rs (EDEM Hertz-Mindlin no-slip, Coulomb cap, CDT or EPSD rolling
// friction, linear cohesion; formulas and sources are documented there). Contract: reads
// the geometry, the relative motion, the pair parameters and the history (tangential
// displacement; the rolling spring's torque under EPSD); returns the force and rolling
// torque on body 1 and the updated history.

struct ContactIn {
    normal: vec3<f32>,   // unit, from body 2 to body 1
    overlap: f32,        // m (> 0)
    v_rel: vec3<f32>,    // velocity of body 1 relative to body 2 at the contact point, m/s
    r_eff: f32,          // m
    w_rel: vec3<f32>,    // w1 - w2, rad/s
    m_eff: f32,          // kg
    lever1: f32,         // m, body 1's centre of mass to the contact point
    radius1: f32,        // m
    radius2: f32,        // m; < 0 for a wall (infinite radius)
    dt: f32,             // s
}

struct ContactOut {
    force: vec3<f32>,
    rolling: vec3<f32>,
    hist: vec3<f32>,      // tangential displacement, m
    roll_hist: vec3<f32>, // the rolling spring's torque on body 1 (EPSD; zero under CDT), N m
}

const ROLLING_CDT: u32 = 0u;
const ROLLING_EPSD: u32 = 1u;
const LIMIT_SPRING_AND_DAMPING: u32 = 0u; // the Coulomb limit bounds spring plus dashpot
const LIMIT_SPRING: u32 = 1u;             // the spring alone (LIGGGHTS's history model)

// The EPSD rolling dashpot's moment of inertia I_r, kg m^2 (rolling_inertia() in
// src/physics/contact.rs): 1.4 m* R1 R2, against a wall 1.4 m* R1^2.
fn rolling_inertia(inp: ContactIn) -> f32 {
    var r2 = inp.radius1;
    if (inp.radius2 >= 0.0) {
        r2 = inp.radius2;
    }
    return 1.4 * inp.m_eff * inp.radius1 * r2;
}

// The overlap the law sees against a compliant wall yielding at fy, N (0: rigid):
// capped at Hertz's overlap for that force, (3 fy / (4 E* sqrt R))^(2/3)
// (yielded_overlap() in src/physics/contact.rs).
fn yielded_overlap(overlap: f32, fy: f32, e_star: f32, radius: f32) -> f32 {
    if (fy <= 0.0) {
        return overlap;
    }
    let d_y = pow(3.0 * fy / (4.0 * e_star * sqrt(radius)), f32(2.0) / f32(3.0));
    return min(overlap, d_y);
}

// pair: (E*, G*, beta, mu_s); mu_r: rolling friction coefficient (0 = off);
// cohesion: cohesion energy density k, J/m^3 (0 = off); rolling_model: ROLLING_CDT or
// ROLLING_EPSD; limit: LIMIT_SPRING_AND_DAMPING or LIMIT_SPRING; roll_visc: the EPSD
// rolling dashpot's damping ratio eta_r (0 = none).
fn hertz_mindlin(inp: ContactIn, pair: vec4<f32>, mu_r: f32, cohesion: f32, rolling_model: u32,
                 rolling_radius: u32, rolling_torsion: u32, clamp_attractive: u32, limit: u32,
                 roll_visc: f32, history: vec3<f32>, roll_history: vec3<f32>) -> ContactOut {
    let e_star = pair.x;
    let g_star = pair.y;
    let beta = pair.z;
    let mu_s = pair.w;
    let n = inp.normal;
    let sqrt_rd = sqrt(inp.r_eff * inp.overlap);
    let sqrt56 = sqrt(f32(5.0) / f32(6.0));
    let fn_el = f32(4.0) / f32(3.0) * e_star * sqrt_rd * inp.overlap;
    let s_n = 2.0 * e_star * sqrt_rd;
    let v_n = dot(inp.v_rel, n);
    let fn_damp = 2.0 * sqrt56 * beta * sqrt(s_n * inp.m_eff) * v_n;
    var f_n = fn_el + fn_damp;
    if (clamp_attractive != 0u) {
        f_n = max(f_n, 0.0);
    }
    let v_t = inp.v_rel - v_n * n;
    var dh = history - dot(history, n) * n;
    dh += v_t * inp.dt;
    let s_t = 8.0 * g_star * sqrt_rd;
    let ft_spring = -s_t * dh;
    let ft_damp = 2.0 * sqrt56 * beta * sqrt(s_t * inp.m_eff) * v_t;
    var f_t = ft_spring + ft_damp;
    let cap = mu_s * abs(f_n);
    let ft_mag = length(f_t);
    if (limit == LIMIT_SPRING) {
        // LIGGGHTS: the spring alone decides; sliding drops the dashpot.
        let spring_mag = length(ft_spring);
        if (spring_mag > cap) {
            // A spring above the limit has S_t > 0, so the division is safe.
            f_t = ft_spring * (cap / spring_mag);
            dh = -f_t / s_t;
        }
    } else if (ft_mag > cap) {
        if (ft_mag > 0.0) {
            f_t *= cap / ft_mag;
        }
        if (s_t > 0.0) {
            dh = -(f_t - ft_damp) / s_t;
        } else {
            dh = vec3<f32>(0.0);
        }
        let lim = cap / max(s_t, 1.17549435e-38);
        let len = length(dh);
        if (len > lim) {
            var unit = vec3<f32>(0.0);
            if (len > 0.0) {
                unit = dh * (1.0 / len);
            }
            dh = unit * lim;
        }
    }
    var r = inp.lever1;
    if (rolling_radius == 1u) {
        if (inp.radius2 >= 0.0) {
            r = inp.radius1 * inp.radius2 / (inp.radius1 + inp.radius2);
        } else {
            r = inp.radius1;
        }
    }
    var rolling = vec3<f32>(0.0);
    var roll_hist = vec3<f32>(0.0);
    if (rolling_model == ROLLING_EPSD) {
        if (mu_r > 0.0) {
            var w_r = inp.w_rel;
            if (rolling_torsion == 0u) {
                w_r = w_r - dot(w_r, n) * n;
            }
            let k_r = s_t * r * r;
            var m = roll_history - k_r * inp.dt * w_r;
            let m_max = mu_r * abs(f_n) * r;
            let m_len = length(m);
            if (m_len > m_max) {
                m *= m_max / m_len;
                rolling = m;
            } else if (roll_visc > 0.0) {
                // Type C's dashpot, below the cap only: C_r = 2 eta_r sqrt(I_r k_r).
                let i_r = rolling_inertia(inp);
                rolling = m - 2.0 * roll_visc * sqrt(i_r * k_r) * w_r;
            } else {
                rolling = m;
            }
            // The history holds the spring alone, never the dashpot.
            roll_hist = m;
        }
    } else {
        let w = length(inp.w_rel);
        if (mu_r > 0.0 && w > 1e-12) {
            rolling = -mu_r * abs(f_n) * r * (inp.w_rel / w);
            if (rolling_torsion == 0u) {
                rolling = rolling - dot(rolling, n) * n;
            }
        }
    }
    // Cohesion (simplified JKR): attraction k pi R* delta, after the friction and rolling limits.
    let f_nc = f_n - cohesion * 3.14159265358979 * inp.r_eff * inp.overlap;
    return ContactOut(f_nc * n + f_t, rolling, dh, roll_hist);
}
