/* A fake OpenHaptics HD library: ABI-compatible with the subset omni-bridge uses (the real
 * signatures and constant values of HD/hdDefines.h, hdDevice.h, hdScheduler.h), with a
 * scheduler thread that calls the scheduled callbacks at the set rate, a simple arm per
 * device, a scripted hand, and hooks in a shared control file. For the tests, and for a lab
 * to rehearse omni-bridge before its unit arrives (docs/real-omni.md, "Rehearse without a
 * unit"). Built with the system C compiler by omni_bridge/fakelib.py
 * (python -m omni_bridge.fakelib build --out DIR): cc -shared -fPIC -pthread.
 *
 * The control file (path in $FAKEHD_CONTROL) holds struct fake_control; the test process
 * maps the same file (tests/support/fakehd.py mirrors the layout) to set joint
 * angles, calibration states and injected errors, and to read back every joint torque the
 * bridge set. Without $FAKEHD_CONTROL the state lives in this process only, with the same
 * defaults as a fresh file.
 *
 * Settings from the environment, read when the library first attaches (its first
 * hdInitDevice or scheduler call), for every device, over what the control file holds (a
 * bad value: one line on stderr, exit 2):
 *   FAKEHD_HAND=sweep|off           the scripted hand (fake_dev.hand)
 *   FAKEHD_HAND_CENTER_RAD=a,b,c    its sweep, in the paper's frame: θ = centre + amplitude
 *   FAKEHD_HAND_AMPLITUDE_RAD=a,b,c    · sin(2π t / period), per joint
 *   FAKEHD_HAND_PERIOD_S=a,b,c
 *   FAKEHD_TRUE_SIGN=s1,s2,s3       the true joint map θ = S A q + o (each +1 or -1)
 *   FAKEHD_TRUE_OFFSET_RAD=a,b,c    its o
 *   FAKEHD_TRUE_ELBOW=absolute|relative  its A
 *   FAKEHD_FRAME_OFFSET_MM=x,y,z    added to HD_CURRENT_POSITION
 *   FAKEHD_SCHED_FIFO=N             the scheduler thread at SCHED_FIFO N (hdStartScheduler)
 *
 * The arm: per HD joint, an inertia with viscous damping driven by the joint torque that
 * was set in the last frame (when force output is enabled), no gravity, soft stops at
 * +-2 rad; or, with hold set, the angles the test wrote. The hand: while it is on and force
 * output is off, it holds the stylus and moves it through a slow sweep, θ_i(t) = c_i +
 * a_i sin(2π t / T_i) in the paper's frame, turned into HD angles through the true joint
 * map (t: hand_t_s, the seconds it has moved); when force output goes on it lets go.
 *
 * What a real unit also shows, each from its device's fields: HD_CURRENT_POSITION, the
 * device's own forward kinematics of its angles through a "true" joint map (θ = S A q + o,
 * as omni_bridge/joint_map.py's to_paper) and the paper's Eq. 40 with the true geometry,
 * plus a frame offset, in mm; the nominal forces and the motor temperatures; the model
 * string. And what a real library does on its own: force output turned off at the next
 * frame (force_off_next), an error from a calibration call (calibration_error), a unit that
 * needs an update at every tick (calibration_update_sticks), an error raised from a frame's
 * begin, its calibration check or its end (inject_error, inject_error_check_calibration,
 * inject_error_end_frame; the tick it fired at: inject_fired_tick), the calibration styles
 * a unit offers (calibration_styles; an encoder reset counted, and counted apart when the
 * scheduler runs: encoder_resets, encoder_resets_running), a stuck scheduler (freeze), and
 * late servo ticks counted (missed_slots). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stddef.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

typedef unsigned int HHD, HDuint, HDenum, HDerror, HDCallbackCode;
typedef unsigned char HDboolean;
typedef unsigned short HDushort;
typedef unsigned long HDulong, HDSchedulerHandle;
typedef long HDlong;
typedef int HDint;
typedef double HDdouble;
typedef float HDfloat;
typedef const char *HDstring;
typedef HDCallbackCode (*HDSchedulerCallback)(void *);
typedef struct { HDerror errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;

#define HD_SUCCESS 0x0000
#define HD_INVALID_ENUM 0x0100
#define HD_INVALID_VALUE 0x0101
#define HD_INVALID_OPERATION 0x0102
#define HD_BAD_HANDLE 0x0104
#define HD_DEVICE_FAULT 0x0300
#define HD_COMM_ERROR 0x0302
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_ILLEGAL_END 0x0401
#define HD_SCHEDULER_FULL 0x0501
#define HD_INVALID_HANDLE 0xFFFFFFFFu
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_JOINT_ANGLES 0x2100
#define HD_CALIBRATION_STYLE 0x2555
#define HD_DEVICE_MODEL_TYPE 0x2501
#define HD_DEVICE_SERIAL_NUMBER 0x2504
#define HD_NOMINAL_MAX_FORCE 0x2603
#define HD_NOMINAL_MAX_CONTINUOUS_FORCE 0x2604
#define HD_MOTOR_TEMPERATURE 0x2605
#define HD_CURRENT_JOINT_TORQUE 0x2703
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
#define HD_CALIBRATION_ENCODER_RESET 1
#define HD_CALIBRATION_AUTO 2
#define HD_CALIBRATION_INKWELL 4

#define FAKE_MAGIC 0x44484b46u /* "FKHD" */
#define FAKE_MAX_DEV 2
#define FAKE_LOG 8192
#define FAKE_NTEMP 6            /* HD_MOTOR_TEMPERATURE: the real library writes up to 6 doubles */

struct fake_dev {               /* 8-byte fields first: no padding anywhere */
    double angles_rad[3];       /* HD joint angles */
    double velocity_rad_s[3];
    double torque_mnm[3];       /* the last joint torque committed by hdEndFrame */
    double max_abs_torque_mnm[3];
    double true_offset_rad[3];  /* the true joint map θ = S A q + o: o (HD_CURRENT_POSITION) */
    double frame_offset_mm[3];  /* added to the Eq. 40 position, in the device's frame [mm] */
    double l1_m, l2_m, ly_m, lz_m; /* the true geometry of Eq. 40 [m] */
    double nominal_max_force_n; /* HD_NOMINAL_MAX_FORCE [N] */
    double nominal_max_continuous_force_n; /* HD_NOMINAL_MAX_CONTINUOUS_FORCE [N] */
    double temperature[FAKE_NTEMP]; /* HD_MOTOR_TEMPERATURE, normalised 0..1 per motor */
    double hand_center_rad[3];  /* the hand's sweep in the paper's frame: θ = c + a sin(2π t / T) */
    double hand_amplitude_rad[3];
    double hand_period_s[3];
    double hand_t_s;            /* t: the seconds the hand has moved the stylus */
    uint64_t torque_sets;       /* frames that set HD_CURRENT_JOINT_TORQUE */
    uint64_t nonzero_while_disabled; /* nonzero torque set after hdDisableDevice or with force off */
    uint64_t inject_fired_tick; /* the scheduler's tick count when an injected error last fired */
    int32_t hold;               /* 1: the test sets angles_rad, the arm does not move */
    int32_t calibration;        /* HD_CALIBRATION_* */
    int32_t inject_error;       /* raised at the next hdBeginFrame of this device, then cleared */
    int32_t inject_error_check_calibration; /* raised at its next hdCheckCalibration, then cleared */
    int32_t inject_error_end_frame; /* raised at its next hdEndFrame, then cleared */
    int32_t buttons;
    int32_t initialized;
    int32_t force_enabled;
    int32_t disabled;           /* hdDisableDevice was called */
    int32_t calibration_updates;
    int32_t true_sign[3];       /* the true joint map: S, +1 or -1 per joint */
    int32_t true_elbow_relative; /* 1: A adds the shoulder to the elbow (θ3 = s3 (q2 + q3) + o3) */
    int32_t force_off_next;     /* at the next hdBeginFrame of this device force output goes off, then cleared */
    int32_t calibration_error;  /* an HD error hdUpdateCalibration pushes (and fails) once, then cleared */
    int32_t hand;               /* 1: while force output is off the hand moves the stylus through its sweep */
    int32_t calibration_update_sticks; /* 1: hdUpdateCalibration succeeds but the device still needs one */
    int32_t calibration_styles; /* HD_CALIBRATION_STYLE: the styles it offers (HD_CALIBRATION_* bits) */
    int32_t encoder_resets;     /* hdUpdateCalibration(HD_CALIBRATION_ENCODER_RESET) calls that reset it */
    int32_t encoder_resets_running; /* ... of them while the scheduler ran (the servo loop's: never wanted) */
    int32_t spare;              /* keeps the layout free of padding */
    char name[32];
    char model[32];             /* hdGetString(HD_DEVICE_MODEL_TYPE); NUL-terminated unless all 32 are used */
};

struct fake_log { uint64_t tick; int32_t dev; int32_t force_enabled; double torque_mnm[3]; double t_s; };

struct fake_control {
    uint32_t magic;
    int32_t ndev;
    double rate_hz;
    uint64_t ticks;
    uint64_t missed_slots;      /* ticks that started more than one period after their deadline */
    int32_t scheduler_running;
    int32_t scheduled;          /* callbacks scheduled (asynchronous) */
    int32_t unscheduled;
    int32_t slow_next_ms;       /* make the next frame take this long (hdBeginFrame sleeps) */
    int32_t fail_init;          /* hdInitDevice fails with HD_DEVICE_FAULT */
    int32_t max_priority_seen;
    int32_t stopped;            /* hdStopScheduler was called */
    int32_t freeze;             /* while nonzero the scheduler thread calls no callback (it sleeps) */
    uint64_t log_n;
    struct fake_dev dev[FAKE_MAX_DEV];
    struct fake_log log[FAKE_LOG];
};

/* the layout rule, checked: 8-byte fields first, no padding (the Python mirror has none) */
_Static_assert(sizeof(struct fake_dev) == offsetof(struct fake_dev, model) + 32 && sizeof(struct fake_dev) % 8 == 0,
               "struct fake_dev is padded");
_Static_assert(offsetof(struct fake_control, dev) == 72 && sizeof(struct fake_log) == 48,
               "struct fake_control is padded");

static struct fake_control *C;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static HHD current = HD_INVALID_HANDLE;
static __thread int in_frame = -1;
static double pending[FAKE_MAX_DEV][3];
static int pending_set[FAKE_MAX_DEV];
static HDErrorInfo errors[16];
static int nerrors;
static struct timespec tick_start;
static volatile int running;        /* the scheduler thread runs */

static void push_error(HDerror code, HHD h) {
    pthread_mutex_lock(&lock);
    if (nerrors < 16) errors[nerrors++] = (HDErrorInfo){code, (int)code, h};
    pthread_mutex_unlock(&lock);
}

/* an injected error of device h, if one is set in *slot: raised once, its tick noted */
static void fire(int32_t *slot, HHD h) {
    int err = __atomic_exchange_n(slot, 0, __ATOMIC_SEQ_CST);
    if (!err) return;
    C->dev[h].inject_fired_tick = C->ticks;
    push_error((HDerror)err, h);
}

/* what a fresh control file holds (tests/support/fakehd.py's Control writes the same) */
static void defaults(struct fake_control *c) {
    memset(c, 0, sizeof *c);
    c->magic = FAKE_MAGIC;
    c->ndev = 2;
    c->rate_hz = 1000.0;
    for (int i = 0; i < FAKE_MAX_DEV; i++) {
        struct fake_dev *d = &c->dev[i];
        d->calibration = HD_CALIBRATION_OK;
        d->calibration_styles = HD_CALIBRATION_INKWELL | HD_CALIBRATION_ENCODER_RESET;
        /* the bridge's default joint map (the HD frame as public drivers have it: Eq. 40 of
         * the HD angles, turret unsigned) and the kinematics' geometry: a default bridge
         * sees a position consistent with its angles */
        d->true_sign[0] = 1; d->true_sign[1] = 1; d->true_sign[2] = 1;
        d->l1_m = 0.133; d->l2_m = 0.133; d->ly_m = 0.023; d->lz_m = 0.168;
        d->nominal_max_force_n = 3.3;            /* the Omni's rating */
        d->nominal_max_continuous_force_n = 0.88;
        for (int k = 0; k < FAKE_NTEMP; k++) d->temperature[k] = 0.2;
        strcpy(d->model, "PHANTOM Omni (fake)");
        /* the hand's sweep: inside configs/default.yaml's joint and elbow limits, slow */
        const double centre[3] = {0.0, 0.45, 0.15}, amplitude[3] = {0.7, 0.4, 0.35}, period[3] = {17.0, 11.0, 7.0};
        memcpy(d->hand_center_rad, centre, sizeof centre);
        memcpy(d->hand_amplitude_rad, amplitude, sizeof amplitude);
        memcpy(d->hand_period_s, period, sizeof period);
    }
    strcpy(c->dev[0].name, "Default Device");
    strcpy(c->dev[1].name, "Omni2");
}

static void refuse(const char *var, const char *value, const char *expected) {
    fprintf(stderr, "fakehd: %s=%s: expected %s\n", var, value, expected);
    exit(2);
}

/* $var as three numbers separated by commas into out; 0 if it is not set */
static int env3(const char *var, double out[3]) {
    const char *s = getenv(var), *p = s;
    if (!s) return 0;
    for (int i = 0; i < 3; i++) {
        char *end;
        double v = strtod(p, &end);
        if (end == p || !isfinite(v)) refuse(var, s, "three numbers separated by commas");
        out[i] = v;
        p = end;
        while (*p == ' ') p++;
        if (i < 2 && *p++ != ',') refuse(var, s, "three numbers separated by commas");
    }
    if (*p) refuse(var, s, "three numbers separated by commas");
    return 1;
}

/* the FAKEHD_* settings (the header comment), for every device */
static void settings(struct fake_control *c) {
    double v[3];
    const char *s;
    for (int i = 0; i < FAKE_MAX_DEV; i++) {
        struct fake_dev *d = &c->dev[i];
        if ((s = getenv("FAKEHD_HAND"))) {
            if (strcmp(s, "sweep") == 0) d->hand = 1;
            else if (strcmp(s, "off") == 0) d->hand = 0;
            else refuse("FAKEHD_HAND", s, "sweep or off");
        }
        if (env3("FAKEHD_HAND_CENTER_RAD", v)) memcpy(d->hand_center_rad, v, sizeof v);
        if (env3("FAKEHD_HAND_AMPLITUDE_RAD", v)) memcpy(d->hand_amplitude_rad, v, sizeof v);
        if (env3("FAKEHD_HAND_PERIOD_S", v)) {
            if (!(v[0] > 0 && v[1] > 0 && v[2] > 0))
                refuse("FAKEHD_HAND_PERIOD_S", getenv("FAKEHD_HAND_PERIOD_S"), "three periods above 0 [s]");
            memcpy(d->hand_period_s, v, sizeof v);
        }
        if (env3("FAKEHD_TRUE_SIGN", v)) {
            for (int k = 0; k < 3; k++)
                if (v[k] != 1.0 && v[k] != -1.0) refuse("FAKEHD_TRUE_SIGN", getenv("FAKEHD_TRUE_SIGN"), "three of 1 and -1");
            for (int k = 0; k < 3; k++) d->true_sign[k] = (int32_t)v[k];
        }
        if (env3("FAKEHD_TRUE_OFFSET_RAD", v)) memcpy(d->true_offset_rad, v, sizeof v);
        if ((s = getenv("FAKEHD_TRUE_ELBOW"))) {
            if (strcmp(s, "absolute") == 0) d->true_elbow_relative = 0;
            else if (strcmp(s, "relative") == 0) d->true_elbow_relative = 1;
            else refuse("FAKEHD_TRUE_ELBOW", s, "absolute or relative");
        }
        if (env3("FAKEHD_FRAME_OFFSET_MM", v)) memcpy(d->frame_offset_mm, v, sizeof v);
    }
}

static void attach(void) {
    if (C) return;
    const char *path = getenv("FAKEHD_CONTROL");
    if (!path || !*path) {            /* no control file: the state in this process only */
        C = mmap(NULL, sizeof(struct fake_control), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
        if (C == MAP_FAILED) { perror("fakehd: mmap"); abort(); }
        defaults(C);
    } else {
        int fd = open(path, O_RDWR | O_CREAT, 0600);
        if (fd < 0) { fprintf(stderr, "fakehd: FAKEHD_CONTROL=%s: %s\n", path, strerror(errno)); exit(2); }
        struct stat st;
        fstat(fd, &st);
        int fresh = st.st_size < (off_t)sizeof(struct fake_control);
        if (fresh && ftruncate(fd, sizeof(struct fake_control)) != 0) { perror("fakehd: ftruncate"); abort(); }
        C = mmap(NULL, sizeof(struct fake_control), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        close(fd);
        if (C == MAP_FAILED) { perror("fakehd: mmap"); abort(); }
        if (fresh || C->magic != FAKE_MAGIC) defaults(C);
    }
    settings(C);
}

static int valid(HHD h) { return C && h < (HHD)C->ndev && C->dev[h].initialized; }

/* ------------------------------------------------------------------ device */
HHD hdInitDevice(HDstring name) {
    attach();
    if (C->fail_init) { push_error(HD_DEVICE_FAULT, HD_INVALID_HANDLE); return HD_INVALID_HANDLE; }
    for (int i = 0; i < C->ndev; i++) {
        if (name == NULL ? i == 0 : strcmp(name, C->dev[i].name) == 0) {
            C->dev[i].initialized = 1;
            C->dev[i].disabled = 0;
            current = (HHD)i;
            return (HHD)i;
        }
    }
    push_error(HD_DEVICE_FAULT, HD_INVALID_HANDLE);
    return HD_INVALID_HANDLE;
}
void hdDisableDevice(HHD h) {
    if (!valid(h)) { push_error(HD_BAD_HANDLE, h); return; }
    C->dev[h].force_enabled = 0;
    C->dev[h].initialized = 0;
    C->dev[h].disabled = 1;
}
void hdMakeCurrentDevice(HHD h) { if (!valid(h)) push_error(HD_BAD_HANDLE, h); else current = h; }
HHD hdGetCurrentDevice(void) { return current; }

void hdBeginFrame(HHD h) {
    if (!valid(h)) { push_error(HD_BAD_HANDLE, h); return; }
    if (in_frame >= 0) { push_error(HD_ILLEGAL_BEGIN, h); return; }
    in_frame = (int)h;
    current = h;
    int slow = __atomic_exchange_n(&C->slow_next_ms, 0, __ATOMIC_SEQ_CST);
    if (slow > 0) usleep((useconds_t)slow * 1000);
    if (__atomic_exchange_n(&C->dev[h].force_off_next, 0, __ATOMIC_SEQ_CST))
        C->dev[h].force_enabled = 0;   /* the library's own safety shutdown: the bridge must notice */
    fire(&C->dev[h].inject_error, h);
}
void hdEndFrame(HHD h) {
    if (in_frame != (int)h) { push_error(HD_ILLEGAL_END, h); return; }
    in_frame = -1;
    fire(&C->dev[h].inject_error_end_frame, h);     /* the frame still ends: its torque is committed */
    struct fake_dev *d = &C->dev[h];
    if (!pending_set[h]) return;
    pending_set[h] = 0;
    int on = d->force_enabled && !d->disabled;
    double *t = pending[h];
    for (int i = 0; i < 3; i++) {
        d->torque_mnm[i] = on ? t[i] : 0.0;
        if (fabs(t[i]) > d->max_abs_torque_mnm[i]) d->max_abs_torque_mnm[i] = fabs(t[i]);
    }
    if (!on && (t[0] != 0.0 || t[1] != 0.0 || t[2] != 0.0)) d->nonzero_while_disabled++;
    d->torque_sets++;
    uint64_t n = __atomic_fetch_add(&C->log_n, 1, __ATOMIC_SEQ_CST);
    struct fake_log *l = &C->log[n % FAKE_LOG];
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    l->tick = C->ticks; l->dev = (int32_t)h; l->force_enabled = on;
    memcpy(l->torque_mnm, t, sizeof l->torque_mnm);
    l->t_s = (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;    /* when the torque took effect */
}

HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {HD_SUCCESS, 0, 0};
    pthread_mutex_lock(&lock);
    if (nerrors > 0) e = errors[--nerrors];   /* most recent first */
    pthread_mutex_unlock(&lock);
    return e;
}
HDstring hdGetErrorString(HDerror code) {
    switch (code) {
    case HD_SUCCESS: return "No error";
    case 0x0101: return "Invalid value";
    case 0x0200: return "Warm motors";
    case 0x0201: return "Exceeded max force";
    case 0x0203: return "Exceeded max velocity";
    case 0x0300: return "Device fault";
    case 0x0302: return "Communication error";
    case 0x0303: return "Communication configuration error";
    case 0x0304: return "Timer error";
    default: return "Fake HD error";
    }
}

void hdEnable(HDenum cap) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    if (cap == HD_FORCE_OUTPUT) C->dev[current].force_enabled = 1;
}
void hdDisable(HDenum cap) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    if (cap == HD_FORCE_OUTPUT) C->dev[current].force_enabled = 0;
}
HDboolean hdIsEnabled(HDenum cap) {
    return valid(current) && cap == HD_FORCE_OUTPUT && C->dev[current].force_enabled;
}

/* HD_CURRENT_POSITION: the true map θ = S A q + o (joint_map.py's to_paper), then Eq. 40 [mm] */
static void position_mm(const struct fake_dev *d, double out[3]) {
    const double *q = d->angles_rad, *o = d->true_offset_rad;
    const int32_t *s = d->true_sign;
    double t1 = s[0] * q[0] + o[0];
    double t2 = s[1] * q[1] + o[1];
    double t3 = s[2] * (d->true_elbow_relative ? q[2] + q[1] : q[2]) + o[2];
    double reach = d->l1_m * cos(t2) + d->l2_m * sin(t3);
    out[0] = 1e3 * (-sin(t1) * reach) + d->frame_offset_mm[0];
    out[1] = 1e3 * (d->l1_m * sin(t2) - d->l2_m * cos(t3) + d->ly_m) + d->frame_offset_mm[1];
    out[2] = 1e3 * (cos(t1) * reach - d->lz_m) + d->frame_offset_mm[2];
}

void hdGetDoublev(HDenum what, HDdouble *out) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    const struct fake_dev *d = &C->dev[current];
    switch (what) {
    case HD_CURRENT_JOINT_ANGLES: memcpy(out, d->angles_rad, 3 * sizeof(double)); break;
    case HD_CURRENT_POSITION: position_mm(d, out); break;
    case HD_NOMINAL_MAX_FORCE: out[0] = d->nominal_max_force_n; break;
    case HD_NOMINAL_MAX_CONTINUOUS_FORCE: out[0] = d->nominal_max_continuous_force_n; break;
    case HD_MOTOR_TEMPERATURE: memcpy(out, d->temperature, FAKE_NTEMP * sizeof(double)); break;
    default: push_error(HD_INVALID_ENUM, current);
    }
}
void hdGetIntegerv(HDenum what, HDint *out) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    if (what == HD_CURRENT_BUTTONS) *out = C->dev[current].buttons;
    else if (what == HD_CALIBRATION_STYLE) *out = C->dev[current].calibration_styles;
    else push_error(HD_INVALID_ENUM, current);
}
void hdSetDoublev(HDenum what, const HDdouble *in) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    if (what != HD_CURRENT_JOINT_TORQUE) { push_error(HD_INVALID_ENUM, current); return; }
    if (in_frame != (int)current) { push_error(HD_INVALID_OPERATION, current); return; }
    memcpy(pending[current], in, 3 * sizeof(double));
    pending_set[current] = 1;
}
static char model_buf[FAKE_MAX_DEV][33];
HDstring hdGetString(HDenum what) {
    if (what == HD_DEVICE_MODEL_TYPE) {
        if (!C || current >= (HHD)C->ndev || current >= FAKE_MAX_DEV) return "PHANTOM Omni (fake)";
        memcpy(model_buf[current], C->dev[current].model, 32);   /* terminated even if all 32 are used */
        model_buf[current][32] = 0;
        return model_buf[current];
    }
    if (what == HD_DEVICE_SERIAL_NUMBER) return "FAKE-0001";
    push_error(HD_INVALID_ENUM, current);
    return NULL;
}

HDenum hdCheckCalibration(void) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return HD_CALIBRATION_NEEDS_MANUAL_INPUT; }
    fire(&C->dev[current].inject_error_check_calibration, current);
    return (HDenum)C->dev[current].calibration;
}
void hdUpdateCalibration(HDenum style) {
    if (!valid(current)) { push_error(HD_BAD_HANDLE, current); return; }
    int err = __atomic_exchange_n(&C->dev[current].calibration_error, 0, __ATOMIC_SEQ_CST);
    if (err) { push_error((HDerror)err, current); return; }   /* the call fails: nothing updated */
    struct fake_dev *d = &C->dev[current];
    /* one style, one the unit offers */
    if (style == 0 || (style & (style - 1)) || !(style & (HDenum)d->calibration_styles)) {
        push_error(HD_INVALID_VALUE, current);
        return;
    }
    d->calibration_updates++;
    if (style == HD_CALIBRATION_ENCODER_RESET) {    /* the encoders zeroed wherever the arm is: calibrated */
        d->encoder_resets++;
        if (running) d->encoder_resets_running++;
        d->calibration = HD_CALIBRATION_OK;
    } else if (d->calibration == HD_CALIBRATION_NEEDS_UPDATE && !d->calibration_update_sticks) {
        d->calibration = HD_CALIBRATION_OK;
    }
}

/* --------------------------------------------------------------- scheduler */
struct sched { HDSchedulerCallback cb; void *data; HDSchedulerHandle handle; int live; };
static struct sched slots[8];
static HDSchedulerHandle next_handle = 1;
static pthread_t thread;

/* the hand: θ(t) on its sweep, into HD angles through the true map (q = (S A)⁻¹ (θ − o)) */
static void step_hand(struct fake_dev *d, double dt) {
    double th[3], thd[3];
    d->hand_t_s += dt;
    for (int i = 0; i < 3; i++) {
        double w = 2.0 * M_PI / d->hand_period_s[i];
        th[i] = d->hand_center_rad[i] + d->hand_amplitude_rad[i] * sin(w * d->hand_t_s);
        thd[i] = d->hand_amplitude_rad[i] * w * cos(w * d->hand_t_s);
    }
    const int32_t *s = d->true_sign;
    const double *o = d->true_offset_rad;
    d->angles_rad[0] = s[0] * (th[0] - o[0]);
    d->angles_rad[1] = s[1] * (th[1] - o[1]);
    d->angles_rad[2] = s[2] * (th[2] - o[2]) - (d->true_elbow_relative ? d->angles_rad[1] : 0.0);
    d->velocity_rad_s[0] = s[0] * thd[0];
    d->velocity_rad_s[1] = s[1] * thd[1];
    d->velocity_rad_s[2] = s[2] * thd[2] - (d->true_elbow_relative ? d->velocity_rad_s[1] : 0.0);
}

static void step_arm(double dt) {
    for (int k = 0; k < C->ndev; k++) {
        struct fake_dev *d = &C->dev[k];
        if (!d->initialized) continue;
        if (d->hand && !d->force_enabled) { step_hand(d, dt); continue; }
        if (d->hold) continue;
        for (int i = 0; i < 3; i++) {
            const double inertia = 1e-3, damping = 5e-3, stop_k = 5.0, stop_b = 0.05;
            double tau = d->force_enabled ? d->torque_mnm[i] * 1e-3 : 0.0;
            double q = d->angles_rad[i], v = d->velocity_rad_s[i];
            if (q > 2.0) tau -= stop_k * (q - 2.0) + stop_b * v;
            if (q < -2.0) tau -= stop_k * (q + 2.0) + stop_b * v;
            v += dt * (tau - damping * v) / inertia;
            d->velocity_rad_s[i] = v;
            d->angles_rad[i] = q + dt * v;
        }
    }
}

static void *scheduler_main(void *arg) {
    (void)arg;
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (running) {
        if (__atomic_load_n(&C->freeze, __ATOMIC_SEQ_CST)) {   /* stuck: alive, calling nothing */
            usleep(1000);
            continue;                      /* the first tick after it is late: a missed slot */
        }
        long period_ns = (long)(1e9 / C->rate_hz);
        next.tv_nsec += period_ns;
        while (next.tv_nsec >= 1000000000L) { next.tv_nsec -= 1000000000L; next.tv_sec++; }
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) == EINTR) {}
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        long late_ns = (now.tv_sec - next.tv_sec) * 1000000000L + (now.tv_nsec - next.tv_nsec);
        if (late_ns > period_ns) C->missed_slots++;
        if (late_ns > 5 * period_ns)
            next = now;                    /* far behind: no burst of catch-up ticks */
        tick_start = now;
        for (int i = 0; i < 8; i++) {
            pthread_mutex_lock(&lock);
            struct sched s = slots[i];
            pthread_mutex_unlock(&lock);
            if (!s.live) continue;
            if (s.cb(s.data) == HD_CALLBACK_DONE) {
                pthread_mutex_lock(&lock);
                if (slots[i].handle == s.handle) slots[i].live = 0;
                pthread_mutex_unlock(&lock);
            }
        }
        step_arm(1.0 / C->rate_hz);
        C->ticks++;
    }
    return NULL;
}

void hdStartScheduler(void) {
    attach();
    if (running) return;
    running = 1;
    C->scheduler_running = 1;
    C->stopped = 0;
    pthread_create(&thread, NULL, scheduler_main, NULL);
    /* FAKEHD_SCHED_FIFO=N: the scheduler thread at SCHED_FIFO priority N, as a library that
     * raises its own servo thread would (omni_bridge.loadbench asks for it; refused quietly
     * without the right) */
    const char *fifo = getenv("FAKEHD_SCHED_FIFO");
    if (fifo && *fifo) {
        char *end;
        long n = strtol(fifo, &end, 10);
        if (*end || n < 1 || n > 99) refuse("FAKEHD_SCHED_FIFO", fifo, "a priority 1 to 99");
        struct sched_param sp = {.sched_priority = (int)n};
        pthread_setschedparam(thread, SCHED_FIFO, &sp);
    }
}
void hdStopScheduler(void) {
    if (!running) return;
    running = 0;
    pthread_join(thread, NULL);
    C->scheduler_running = 0;
    C->stopped = 1;
}
void hdSetSchedulerRate(HDulong rate) {
    attach();
    if (rate < 100 || rate > 2000) { push_error(HD_INVALID_VALUE, current); return; }
    C->rate_hz = (double)rate;
}
HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort priority) {
    attach();
    pthread_mutex_lock(&lock);
    for (int i = 0; i < 8; i++) {
        if (!slots[i].live) {
            /* handles above 2^32: a caller that truncates HDSchedulerHandle to 32 bits loses them */
            slots[i] = (struct sched){cb, data, (1ul << 33) + next_handle++, 1};
            C->scheduled++;
            if (priority > C->max_priority_seen) C->max_priority_seen = priority;
            HDSchedulerHandle h = slots[i].handle;
            pthread_mutex_unlock(&lock);
            return h;
        }
    }
    pthread_mutex_unlock(&lock);
    push_error(HD_SCHEDULER_FULL, current);
    return 0;
}
void hdUnschedule(HDSchedulerHandle h) {
    pthread_mutex_lock(&lock);
    for (int i = 0; i < 8; i++) {
        if (slots[i].live && slots[i].handle == h) { slots[i].live = 0; C->unscheduled++; }
    }
    pthread_mutex_unlock(&lock);
}
HDdouble hdGetSchedulerTimeStamp(void) {
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)(now.tv_sec - tick_start.tv_sec) + 1e-9 * (double)(now.tv_nsec - tick_start.tv_nsec);
}

/* test hook: the size of the control structure, to check the Python mirror's layout */
size_t fakehd_control_size(void) { return sizeof(struct fake_control); }

/* test hook: the arm's and the hand's step of one tick, without the scheduler */
void fakehd_step(double dt) { attach(); step_arm(dt); }
