// Time one tick of zenarm's sim tick-bench scene in MuJoCo's C API.
//
// The model comes from mujoco_model.py (built from our URDF; the .mjb holds its exact
// doubles, the .xml the same model at 6 significant digits). One tick does what zenarm's
// World::step + distances_into does:
//
//   mj_step1            kinematics, mass matrix M(q), bias forces at the current state
//   distances           mj_geomDistance (with closest points) of every arm capsule to
//                       every sphere, distmax 10 m: the state the previous step produced
//   drive               zenarm's computed-torque PD (services/sim/src/world/drives.rs):
//                         v* = wn/(2 zeta) (q* - q) + qd*, scaled as a whole into the
//                              joint velocity limits
//                         a  = 2 zeta wn (v* - qd)        (= wn^2 (q* - q) + 2 zeta wn (qd* - qd))
//                         b  = c qd + g(q)                 (damping and gravity, no Coriolis)
//                         tau = clamp(s M a + b, +-cap), s the largest in [0, 1] keeping
//                              every joint within its cap
//                       M a by mj_mulM (MuJoCo's sparse M); g(q) = -m J_com^T g from one
//                       subtree centre-of-mass Jacobian; tau written to qfrc_applied
//   mj_step2            actuation (none), acceleration, constraints, Euler integration
//
// zenarm computes its distances after the step; here they are computed after the next
// mj_step1, which has just done the kinematics: the same work once per tick, the
// distances of tick k read at the start of tick k+1.
//
// Build (compare_tick.sh does this; MJ = the mujoco wheel's package folder):
//   gcc -O2 -o mujoco_tick mujoco_tick.c -I$MJ/include -L$MJ -l:libmujoco.so.4.0.1 -Wl,-rpath,$MJ -lm
// Run:
//   mujoco_tick MODEL.mjb [--seconds S] [--repeats R] [--warmup S] [--json PATH]
// Prints us per tick (median of the repeats, and every repeat) for the tick, for the tick
// without distances, and for a bare mj_step loop, then sanity checks.

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <mujoco/mujoco.h>

#define RATE_HZ 240.0  // tick.rs: target[0] = 0.3 sin(tick / 240)
#define MAX_DOF 16
#define MAX_GEOM 64
#define MAX_REPEATS 64

typedef struct {
  const mjModel* m;
  mjData* d;
  int ndof, root;
  int caps[MAX_GEOM], ncaps, spheres[MAX_GEOM], nspheres;
  double ready[MAX_DOF], cap[MAX_DOF], vlim[MAX_DOF], wn, zeta;
  double* jac;  // 3 x nv
  double dist[MAX_GEOM * MAX_GEOM], fromto[6];
  long tick;
} Scene;

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

static const double* numeric(const mjModel* m, const char* name, int size) {
  int id = mj_name2id(m, mjOBJ_NUMERIC, name);
  if (id < 0 || m->numeric_size[id] != size) {
    fprintf(stderr, "the model has no numeric %s of size %d (build it with mujoco_model.py)\n", name, size);
    exit(1);
  }
  return m->numeric_data + m->numeric_adr[id];
}

// The target of tick k: the ready pose, joint 1 swinging 0.3 sin(t) rad.
static void target(const Scene* s, long tick, double* q) {
  memcpy(q, s->ready, sizeof(double) * s->ndof);
  q[0] = 0.3 * sin(tick / RATE_HZ);
}

static void distances(Scene* s) {
  for (int i = 0; i < s->nspheres; i++)
    for (int c = 0; c < s->ncaps; c++)
      s->dist[i * s->ncaps + c] = mj_geomDistance(s->m, s->d, s->caps[c], s->spheres[i], 10.0, s->fromto);
}

// zenarm's drive law (see the header), into qfrc_applied. Needs mj_step1's M and frames.
static void drive(Scene* s, const double* qt) {
  const mjModel* m = s->m;
  mjData* d = s->d;
  int n = s->ndof;
  double v[MAX_DOF], a[MAX_DOF], ma[MAX_DOF], b[MAX_DOF];
  double vscale = 1.0;
  for (int k = 0; k < n; k++) {
    v[k] = s->wn / (2.0 * s->zeta) * (qt[k] - d->qpos[k]);  // + qd* = 0
    if (fabs(v[k]) > s->vlim[k]) vscale = fmin(vscale, s->vlim[k] / fabs(v[k]));
  }
  for (int k = 0; k < n; k++) a[k] = 2.0 * s->zeta * s->wn * (vscale * v[k] - d->qvel[k]);
  mj_mulM(m, d, ma, a);
  // g(q) = -sum_i m_i J_i^T g = -m_arm J_com^T g, with J_com the arm's subtree-COM Jacobian.
  mj_jacSubtreeCom(m, d, s->jac, s->root);
  double marm = m->body_subtreemass[s->root];
  for (int k = 0; k < n; k++) {
    double g = 0.0;
    for (int r = 0; r < 3; r++) g -= s->jac[r * m->nv + k] * m->opt.gravity[r];
    b[k] = m->dof_damping[k] * d->qvel[k] + marm * g;
  }
  double scale = 1.0;
  for (int k = 0; k < n; k++) {
    double room = ma[k] > 0.0 ? s->cap[k] - b[k] : -s->cap[k] - b[k];
    if (ma[k] != 0.0) scale = fmin(scale, fmax(room / ma[k], 0.0));
  }
  for (int k = 0; k < n; k++)
    d->qfrc_applied[k] = fmin(fmax(scale * ma[k] + b[k], -s->cap[k]), s->cap[k]);
}

static void tick(Scene* s, int with_distances) {
  double qt[MAX_DOF];
  mj_step1(s->m, s->d);
  if (with_distances) distances(s);
  target(s, s->tick, qt);
  drive(s, qt);
  mj_step2(s->m, s->d);
  s->tick++;
}

static void reset(Scene* s) {
  mj_resetData(s->m, s->d);
  memcpy(s->d->qpos, s->ready, sizeof(double) * s->ndof);
  mj_forward(s->m, s->d);
  s->tick = 0;
}

static int cmp(const void* x, const void* y) {
  double a = *(const double*)x, b = *(const double*)y;
  return (a > b) - (a < b);
}

static double median(double* v, int n) {
  double c[MAX_REPEATS];
  memcpy(c, v, sizeof(double) * n);
  qsort(c, n, sizeof(double), cmp);
  return n % 2 ? c[n / 2] : 0.5 * (c[n / 2 - 1] + c[n / 2]);
}

// us per tick of `kind` (0: bare mj_step, 1: tick without distances, 2: tick) over
// batches of 240 for `seconds` of wall time. The bare step holds the ready pose only by
// constant gravity torques, an unstable balance: each batch restarts it from rest there
// (two copies, no recomputation), so it never drifts into the joint limits.
static double timed(Scene* s, int kind, double seconds) {
  long done = 0;
  double start = now(), elapsed;
  do {
    if (kind == 0) {
      memcpy(s->d->qpos, s->ready, sizeof(double) * s->ndof);
      memset(s->d->qvel, 0, sizeof(double) * s->ndof);
    }
    for (int i = 0; i < 240; i++) {
      if (kind == 0) {
        mj_step(s->m, s->d);
        s->tick++;
      } else {
        tick(s, kind == 2);
      }
    }
    done += 240;
    elapsed = now() - start;
  } while (elapsed < seconds);
  return elapsed / done * 1e6;
}

static double max_q_error(const Scene* s) {
  double qt[MAX_DOF], e = 0.0;
  target(s, s->tick - 1, qt);
  for (int k = 0; k < s->ndof; k++) e = fmax(e, fabs(s->d->qpos[k] - qt[k]));
  return e;
}

// The drive's sanity: with M-scaling and gravity compensation the closed loop is
// q'' = wn^2 (q* - q) - 2 zeta wn q' on every joint (qd* = 0; Coriolis, not compensated,
// is small at 0.3 rad/s), so joint 1 follows q* = 0.3 sin(t) with the gain and phase of
// H = wn^2 / (wn^2 - w^2 + 2 zeta wn w i) at w = 1 rad/s and the others hold the ready pose.
// Returns |q1 - that prediction|; *hold gets max |q_k - ready_k| over the other joints.
static double drive_check(const Scene* s, double* hold) {
  double re = s->wn * s->wn - 1.0, im = 2.0 * s->zeta * s->wn;
  double predicted = 0.3 * s->wn * s->wn / hypot(re, im) * sin(s->tick / RATE_HZ - atan2(im, re));
  *hold = 0.0;
  for (int k = 1; k < s->ndof; k++) *hold = fmax(*hold, fabs(s->d->qpos[k] - s->ready[k]));
  return fabs(s->d->qpos[0] - predicted);
}

// Independent check of mj_geomDistance: segment-point distance minus the two radii.
static double distance_check(Scene* s) {
  const mjModel* m = s->m;
  const mjData* d = s->d;
  double worst = 0.0;
  for (int i = 0; i < s->nspheres; i++) {
    const double* c = d->geom_xpos + 3 * s->spheres[i];
    for (int k = 0; k < s->ncaps; k++) {
      int g = s->caps[k];
      const double *p = d->geom_xpos + 3 * g, *x = d->geom_xmat + 9 * g;
      double h = m->geom_size[3 * g + 1], t = 0.0, r2 = 0.0;
      for (int j = 0; j < 3; j++) t += (c[j] - p[j]) * x[3 * j + 2];  // along the local z
      t = fmin(fmax(t, -h), h);
      for (int j = 0; j < 3; j++) r2 += pow(c[j] - p[j] - t * x[3 * j + 2], 2);
      double want = sqrt(r2) - m->geom_size[3 * g] - m->geom_size[3 * s->spheres[i]];
      worst = fmax(worst, fabs(s->dist[i * s->ncaps + k] - want));
    }
  }
  return worst;
}

int main(int argc, char** argv) {
  const char *path = NULL, *json = NULL;
  double seconds = 2.0, warmup = 1.0;
  int repeats = 5;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
    else if (!strcmp(argv[i], "--repeats") && i + 1 < argc) repeats = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--warmup") && i + 1 < argc) warmup = atof(argv[++i]);
    else if (!strcmp(argv[i], "--json") && i + 1 < argc) json = argv[++i];
    else if (!path && argv[i][0] != '-') path = argv[i];
    else path = NULL, i = argc;
  }
  if (!path || repeats < 1 || repeats > MAX_REPEATS) {
    fprintf(stderr, "usage: %s MODEL.mjb|MODEL.xml [--seconds S] [--repeats R<=%d] [--warmup S] [--json PATH]\n",
            argv[0], MAX_REPEATS);
    return 2;
  }
  char error[1000] = "";
  size_t len = strlen(path);
  mjModel* m = len > 4 && !strcmp(path + len - 4, ".mjb") ? mj_loadModel(path, NULL)
                                                         : mj_loadXML(path, NULL, error, sizeof(error));
  if (!m) {
    fprintf(stderr, "cannot load %s: %s\n", path, error);
    return 1;
  }
  Scene s = {.m = m, .d = mj_makeData(m), .ndof = m->nv, .root = m->jnt_bodyid[0]};
  if (m->nv > MAX_DOF || m->ngeom > MAX_GEOM || m->nv != m->njnt || m->nkey < 1) {
    fprintf(stderr, "unexpected model: %ld dofs, %ld joints, %ld geoms, %ld keys\n", (long)m->nv, (long)m->njnt,
            (long)m->ngeom, (long)m->nkey);
    return 1;
  }
  for (int g = 0; g < m->ngeom; g++) {
    if (m->geom_type[g] == mjGEOM_CAPSULE) s.caps[s.ncaps++] = g;
    else if (m->geom_type[g] == mjGEOM_SPHERE) s.spheres[s.nspheres++] = g;
  }
  const double* vlim = numeric(m, "zenarm_velocity_limit", m->nv);
  const double* drive_gains = numeric(m, "zenarm_drive_wn_zeta", 2);
  s.wn = drive_gains[0];
  s.zeta = drive_gains[1];
  for (int k = 0; k < m->nv; k++) {
    s.ready[k] = m->key_qpos[k];
    s.cap[k] = m->jnt_actfrcrange[2 * k + 1];
    s.vlim[k] = vlim[k];
  }
  s.jac = calloc(3 * m->nv, sizeof(double));

  double tick_us[MAX_REPEATS], physics_us[MAX_REPEATS], step_us[MAX_REPEATS], q_error[MAX_REPEATS];
  double follow = 0.0, hold = 0.0, h;
  // The tick, continuing from the warm-up as criterion's iterations do.
  reset(&s);
  timed(&s, 2, warmup);
  for (int r = 0; r < repeats; r++) {
    tick_us[r] = timed(&s, 2, seconds);
    q_error[r] = max_q_error(&s);
    follow = fmax(follow, drive_check(&s, &h));
    hold = fmax(hold, h);
  }
  tick(&s, 1);  // fresh distances at the state of the last step, for the checks
  double min_distance = INFINITY;
  for (int i = 0; i < s.nspheres * s.ncaps; i++) min_distance = fmin(min_distance, s.dist[i]);
  double check = distance_check(&s);
  long ticks_total = s.tick;
  int contacts = s.d->ncon;
  // The same without the distances.
  reset(&s);
  timed(&s, 1, warmup);
  for (int r = 0; r < repeats; r++) physics_us[r] = timed(&s, 1, seconds);
  // Bare mj_step from rest at the ready pose, holding it with constant gravity torques
  // (drift: after the last batch of 240 steps, 1 s of sim time).
  reset(&s);
  mj_jacSubtreeCom(m, s.d, s.jac, s.root);
  for (int k = 0; k < m->nv; k++) {
    double g = 0.0;
    for (int r = 0; r < 3; r++) g -= s.jac[r * m->nv + k] * m->opt.gravity[r];
    s.d->qfrc_applied[k] = m->body_subtreemass[s.root] * g;
  }
  timed(&s, 0, warmup);
  for (int r = 0; r < repeats; r++) step_us[r] = timed(&s, 0, seconds);
  double step_drift = 0.0;
  for (int k = 0; k < m->nv; k++) step_drift = fmax(step_drift, fabs(s.d->qpos[k] - s.ready[k]));

  double tick_med = median(tick_us, repeats), phys_med = median(physics_us, repeats);
  double step_med = median(step_us, repeats);
  printf("MuJoCo %s, %s: %d capsules, %d sphere(s), %ld ticks\n", mj_versionString(), path, s.ncaps,
         s.nspheres, ticks_total);
  printf("tick (step1, distances, drive, step2): %.2f us median (%.0f ticks/s); repeats:", tick_med,
         1e6 / tick_med);
  for (int r = 0; r < repeats; r++) printf(" %.2f", tick_us[r]);
  printf("\ntick without distances:                %.2f us median; repeats:", phys_med);
  for (int r = 0; r < repeats; r++) printf(" %.2f", physics_us[r]);
  printf("\nbare mj_step (constant gravity torques): %.2f us median; repeats:", step_med);
  for (int r = 0; r < repeats; r++) printf(" %.2f", step_us[r]);
  printf("\nmax |q - target| at the end of each repeat, rad:");
  for (int r = 0; r < repeats; r++) printf(" %.2e", q_error[r]);
  printf("\njoint 1 vs the closed-loop prediction: %.1e rad; joints 2-7 vs the ready pose: %.1e rad",
         follow, hold);
  printf("\nmin distance %.4f m, |mj_geomDistance - segment formula| <= %.1e m, contacts at the end %d, "
         "bare-step drift %.1e rad\n",
         min_distance, check, contacts, step_drift);
  if (json) {
    FILE* f = fopen(json, "w");
    if (!f) {
      perror(json);
      return 1;
    }
    fprintf(f, "{\"engine\": \"mujoco\", \"version\": \"MuJoCo %s (C)\", \"spheres\": %d, ", mj_versionString(),
            s.nspheres);
    fprintf(f, "\"tick_us_median\": %.4f, \"ticks_per_s\": %.1f, \"tick_us_repeats\": [", tick_med, 1e6 / tick_med);
    for (int r = 0; r < repeats; r++) fprintf(f, "%s%.4f", r ? ", " : "", tick_us[r]);
    fprintf(f, "], \"tick_without_distances_us_median\": %.4f, \"mj_step_us_median\": %.4f, ", phys_med, step_med);
    fprintf(f, "\"max_q_error_rad_end_of_repeats\": [");
    for (int r = 0; r < repeats; r++) fprintf(f, "%s%.3e", r ? ", " : "", q_error[r]);
    fprintf(f, "], \"drive_joint1_vs_prediction_rad\": %.3e, \"drive_hold_error_rad\": %.3e", follow, hold);
    fprintf(f, ", \"min_distance_m\": %.6f, \"distance_check_max_abs_m\": %.3e, \"ticks_total\": %ld}\n",
            min_distance, check, ticks_total);
    fclose(f);
  }
  int ok = s.ncaps == 10 && check < 1e-9 && min_distance > 0.0;
  ok = ok && follow < 5e-3 && hold < 5e-3;
  free(s.jac);
  mj_deleteData(s.d);
  mj_deleteModel(m);
  if (!ok) fprintf(stderr, "sanity check failed (capsules, distances or tracking)\n");
  return ok ? 0 : 1;
}
