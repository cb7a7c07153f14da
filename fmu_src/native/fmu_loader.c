/* The FMU's own binary (binaries/linux64/<model>.so): it brings in the
 * Python that the FMU was built with, then hands every FMI call to
 * pythonfmu's binary (<model>.pythonfmu.so beside it).
 *
 * Why it exists (docs/TOOLCHAINS.md, section "C and C++ hosts"):
 * - pythonfmu 0.7.0's binary leaves the Python C API undefined and does not
 *   link libpython, so a C/C++ host cannot load it. This loader dlopens the
 *   recorded interpreter's libpython with RTLD_GLOBAL first.
 * - pythonfmu starts the interpreter with whatever Python its process finds
 *   and finalizes it when its library is unloaded; Py_FinalizeEx with the
 *   project's scipy crashes. pythonfmu starts and finalizes the interpreter
 *   only when nobody else has started it, so this loader starts it (from the
 *   environment recorded in resources/vrcosim-python.cfg, or the one named
 *   by VRCOSIM_FMU_PYTHON) and never finalizes it: the interpreter lives
 *   until the process exits, like any library the host loaded.
 * - A missing or broken environment is found here, before pythonfmu runs
 *   the slave script (on failure pythonfmu finalizes the interpreter under
 *   the host and throws std::logic_error from a null string), and reported
 *   through the host's logger with fmi2Instantiate returning NULL.
 * - pythonfmu returns fmi2Fatal for any Python exception and logs only when
 *   the host asked for debug logging. The slave refuses an out-of-order call
 *   (fmu_src/common.py, refuse()) through a process-wide refusal channel of
 *   this loader; the call then returns fmi2Error with its message. pythonfmu
 *   always logs to this loader, which forwards errors and warnings always and
 *   the rest only when the host turned logging on.
 *
 * The loader is written against the FMI 2.0 C API as the standard defines
 * it; its types are declared here so that it needs no header but Python's
 * (for PyConfig's layout, which is why the FMU is tied to the Python
 * version it was built with). It calls Python only through function
 * pointers, so it links nothing but libc and libdl.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

/* -- FMI 2.0 types ------------------------------------------------------- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated }
    fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))
#define MESSAGE_MAX 4096

/* -- the refusal channel -------------------------------------------------- */
/* One per process: the first loader to start registers its channel with the
 * Python side (fmu_src.common.refusal_channel) and every loader of the
 * process gets that one back, so a refusal made while any FMU's call is in
 * progress is seen by the loader that made the call (calls are synchronous
 * and Python runs in the calling thread). */
typedef struct {
    void (*refuse)(const char *message);
    int (*take)(char *out, size_t size);
    /* from here on, only in a channel whose magic is CHANNEL_MAGIC (a loader
     * of an older build has the two fields above alone) */
    unsigned long long magic;
    void (*offer)(void *window);        /* the slave offers its signal window */
    void *(*take_offer)(void);          /* the loader takes it, once */
} RefusalChannel;

#define CHANNEL_MAGIC 0x76726373696d3032ULL     /* "vrcsim02" */

static __thread char refusal_text[MESSAGE_MAX];
static __thread int refusal_pending;

static void channel_refuse(const char *message)
{
    snprintf(refusal_text, sizeof refusal_text, "%s", message ? message : "refused");
    refusal_pending = 1;
}

static int channel_take(char *out, size_t size)
{
    if (!refusal_pending)
        return 0;
    refusal_pending = 0;
    snprintf(out, size, "%s", refusal_text);
    return 1;
}

static __thread void *offered_window;

static void channel_offer(void *window) { offered_window = window; }

static void *channel_take_offer(void)
{
    void *window = offered_window;
    offered_window = NULL;
    return window;
}

static RefusalChannel own_channel = {channel_refuse, channel_take, CHANNEL_MAGIC, channel_offer,
                                     channel_take_offer};
static RefusalChannel *channel = &own_channel;

/* -- Python, through function pointers ------------------------------------ */
#define PYTHON_API(X)                 \
    X(Py_IsInitialized)               \
    X(PyConfig_InitIsolatedConfig)    \
    X(PyConfig_SetBytesString)        \
    X(PyConfig_Clear)                 \
    X(Py_InitializeFromConfig)        \
    X(PyStatus_Exception)             \
    X(PyEval_SaveThread)              \
    X(PyGILState_Ensure)              \
    X(PyGILState_Release)             \
    X(PyDict_New)                     \
    X(PyDict_SetItemString)           \
    X(PyDict_GetItemString)           \
    X(PyUnicode_DecodeFSDefault)      \
    X(PyUnicode_FromString)           \
    X(PyUnicode_AsUTF8)               \
    X(PyLong_FromVoidPtr)             \
    X(PyLong_AsVoidPtr)               \
    X(PyRun_StringFlags)              \
    X(PyErr_Clear)                    \
    X(PyErr_Fetch)                    \
    X(PyObject_Repr)                  \
    X(PyObject_CallNoArgs)            \
    X(PyLong_AsLong)                  \
    X(Py_IncRef)                      \
    X(Py_DecRef)

static struct {
#define DECLARE(name) __typeof__(name) *name;
    PYTHON_API(DECLARE)
#undef DECLARE
} py;

/* -- this FMU's files ----------------------------------------------------- */
static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready;            /* the interpreter runs and py is filled */
static char binaries_dir[PATH_MAX]; /* folder of this library */
static char model_name[256];        /* this library's file name without .so */

static void locate_self(void)
{
    Dl_info info;
    if (binaries_dir[0] || !dladdr((void *)locate_self, &info) || !info.dli_fname)
        return;
    char path[PATH_MAX];
    if (!realpath(info.dli_fname, path))
        snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    const char *file = slash ? slash + 1 : path;
    snprintf(model_name, sizeof model_name, "%s", file);
    char *dot = strstr(model_name, ".so");
    if (dot)
        *dot = '\0';
    if (slash) {
        *slash = '\0';
        snprintf(binaries_dir, sizeof binaries_dir, "%s", path);
    } else {
        snprintf(binaries_dir, sizeof binaries_dir, ".");
    }
}

/* The folder named by fmuResourceLocation (a file URI), percent-decoded;
 * without one, resources/ beside binaries/<platform>/. */
static int resources_path(fmi2String location, char *out, size_t size)
{
    if (location && strncmp(location, "file:", 5) == 0) {
        const char *p = location + 5;
        if (strncmp(p, "///", 3) == 0)
            p += 2;
        else if (strncmp(p, "//localhost/", 12) == 0)
            p += 11;
        size_t n = 0;
        for (; *p && n + 1 < size; ++p) {
            if (p[0] == '%' && p[1] && p[2]) {
                char hex[3] = {p[1], p[2], 0};
                out[n++] = (char)strtol(hex, NULL, 16);
                p += 2;
            } else {
                out[n++] = *p;
            }
        }
        out[n] = '\0';
        while (n > 1 && out[n - 1] == '/')
            out[--n] = '\0';
        return n > 0;
    }
    if (!binaries_dir[0])
        return 0;
    snprintf(out, size, "%s/../../resources", binaries_dir);
    return 1;
}

/* -- messages ------------------------------------------------------------- */
/* The logger's message is a printf format. A host that expands it (most C
 * hosts) and one that prints it as it is (fmpy) must both show the text,
 * so the text itself is the format, with each % doubled. */
static void host_log(const fmi2CallbackFunctions *host, fmi2String name, fmi2Status status,
                     fmi2String category, const char *text)
{
    char format[2 * MESSAGE_MAX];
    size_t n = 0;
    for (const char *p = text; *p && n + 2 < sizeof format; ++p) {
        format[n++] = *p;
        if (*p == '%')
            format[n++] = '%';
    }
    format[n] = '\0';
    host->logger(host->componentEnvironment, name, status, category, format);
}

typedef struct {
    const fmi2CallbackFunctions *host;
    fmi2String instance_name;
} Reporter;

static void report(const Reporter *to, fmi2Status status, const char *format, ...)
{
    char text[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (to && to->host && to->host->logger)
        host_log(to->host, to->instance_name, status,
                 status >= fmi2Error ? "logStatusError" : "logAll", text);
    else
        fprintf(stderr, "%s: %s\n", model_name[0] ? model_name : "FMU", text);
}

/* -- the environment ------------------------------------------------------ */
typedef struct {
    char executable[PATH_MAX];
    char version[32];   /* major.minor the FMU was built with */
    char requires[512]; /* modules that must import, space-separated */
    char libpython[PATH_MAX];
    char found_version[64];
} Environment;

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' '))
        s[--n] = '\0';
}

static int read_environment(const char *resources, Environment *env, const Reporter *to)
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/vrcosim-python.cfg", resources);
    FILE *f = fopen(path, "r");
    if (!f) {
        report(to, fmi2Error, "%s.fmu: cannot read %s (%s): the FMU's record of its Python "
               "environment is missing; rebuild it with vrcosim build", model_name, path,
               strerror(errno));
        return 0;
    }
    char line[PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        trim(line);
        char *eq = strchr(line, '=');
        if (line[0] == '#' || !eq)
            continue;
        *eq = '\0';
        const char *value = eq + 1;
        if (!strcmp(line, "executable"))
            snprintf(env->executable, sizeof env->executable, "%s", value);
        else if (!strcmp(line, "version"))
            snprintf(env->version, sizeof env->version, "%s", value);
        else if (!strcmp(line, "requires"))
            snprintf(env->requires, sizeof env->requires, "%s", value);
    }
    fclose(f);
    const char *chosen = getenv("VRCOSIM_FMU_PYTHON");
    if (chosen && *chosen)
        snprintf(env->executable, sizeof env->executable, "%s", chosen);
    if (!env->executable[0] || !env->version[0]) {
        report(to, fmi2Error, "%s.fmu: %s names no executable or no version; rebuild the "
               "FMU with vrcosim build", model_name, path);
        return 0;
    }
    return 1;
}

/* Ask the chosen interpreter for its version and its libpython: it runs
 * resources/python_query.py (the same script the build ran). */
static int query_interpreter(const char *resources, Environment *env, const Reporter *to)
{
    const char *source = getenv("VRCOSIM_FMU_PYTHON") && *getenv("VRCOSIM_FMU_PYTHON")
                             ? " (from VRCOSIM_FMU_PYTHON)" : "";
    if (access(env->executable, X_OK) != 0) {
        report(to, fmi2Error, "%s.fmu: the Python %s%s cannot be run (%s): set "
               "VRCOSIM_FMU_PYTHON to a Python %s executable that imports %s", model_name,
               env->executable, source, strerror(errno), env->version, env->requires);
        return 0;
    }
    char script[PATH_MAX];
    snprintf(script, sizeof script, "%s/python_query.py", resources);
    int pipe_fd[2];
    if (pipe(pipe_fd) != 0) {
        report(to, fmi2Error, "%s.fmu: pipe: %s", model_name, strerror(errno));
        return 0;
    }
    pid_t pid = fork();
    if (pid < 0) {
        report(to, fmi2Error, "%s.fmu: fork: %s", model_name, strerror(errno));
        close(pipe_fd[0]);
        close(pipe_fd[1]);
        return 0;
    }
    if (pid == 0) {
        dup2(pipe_fd[1], STDOUT_FILENO);
        close(pipe_fd[0]);
        close(pipe_fd[1]);
        execl(env->executable, env->executable, "-I", script, (char *)NULL);
        _exit(127);
    }
    close(pipe_fd[1]);
    char output[2 * PATH_MAX] = "";
    size_t used = 0;
    ssize_t got;
    while (used + 1 < sizeof output &&
           (got = read(pipe_fd[0], output + used, sizeof output - 1 - used)) != 0) {
        if (got < 0) {
            if (errno == EINTR)
                continue;
            break;
        }
        used += (size_t)got;
    }
    output[used] = '\0';
    close(pipe_fd[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR)
        ;
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        report(to, fmi2Error, "%s.fmu: the Python %s%s does not run (%s %d): set "
               "VRCOSIM_FMU_PYTHON to a Python %s executable that imports %s",
               model_name, env->executable, source,
               WIFEXITED(status) ? "exit status" : "signal",
               WIFEXITED(status) ? WEXITSTATUS(status) : WTERMSIG(status), env->version,
               env->requires);
        return 0;
    }
    /* three lines: major.minor, libpython (empty when not shared), full version */
    char *line2 = strchr(output, '\n');
    char *line3 = line2 ? strchr(line2 + 1, '\n') : NULL;
    if (!line2 || !line3) {
        report(to, fmi2Error, "%s.fmu: unexpected answer from %s %s", model_name,
               env->executable, script);
        return 0;
    }
    *line2++ = '\0';
    *line3++ = '\0';
    trim(line3);
    snprintf(env->libpython, sizeof env->libpython, "%s", line2);
    snprintf(env->found_version, sizeof env->found_version, "%s", line3);
    if (strcmp(output, env->version) != 0) {
        report(to, fmi2Error, "%s.fmu was built for Python %s; %s%s is Python %s: set "
               "VRCOSIM_FMU_PYTHON to a Python %s executable, or rebuild the FMU with that "
               "Python", model_name, env->version, env->executable, source, line3,
               env->version);
        return 0;
    }
    if (!env->libpython[0]) {
        report(to, fmi2Error, "%s.fmu: %s%s has no shared libpython (built without "
               "--enable-shared), so it cannot run inside a C/C++ host: set "
               "VRCOSIM_FMU_PYTHON to a Python %s built with a shared library", model_name,
               env->executable, source, env->version);
        return 0;
    }
    return 1;
}

static int resolve_python(void *handle, const Reporter *to)
{
#define RESOLVE(name)                                                                 \
    py.name = (__typeof__(name) *)dlsym(handle, #name);                               \
    if (!py.name) {                                                                   \
        report(to, fmi2Error, "%s.fmu: the Python library has no %s", model_name, #name); \
        return 0;                                                                     \
    }
    PYTHON_API(RESOLVE)
#undef RESOLVE
    return 1;
}

/* Start the interpreter once per process, or use the one already running
 * (a Python host, or another FMU's loader). Called with start_lock held. */
static int start_python(const char *resources, const Environment *env_in, const Reporter *to)
{
    if (python_ready)
        return 1;
    /* a Python host: the C API is already in the process */
    void *running = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (running && ((int (*)(void))running)()) {
        if (!resolve_python(RTLD_DEFAULT, to))
            return 0;
        python_ready = 1;
        return 1;
    }
    Environment env = *env_in;
    if (!query_interpreter(resources, &env, to))
        return 0;
    void *lib = dlopen(env.libpython, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE);
    if (!lib) {
        report(to, fmi2Error, "%s.fmu: cannot load %s: %s", model_name, env.libpython,
               dlerror());
        return 0;
    }
    if (!resolve_python(lib, to))
        return 0;
    if (py.Py_IsInitialized()) {
        python_ready = 1;
        return 1;
    }
    /* isolated: the host's PYTHON* variables and user site do not leak in,
     * and Python installs no signal handlers (Ctrl-C stays the host's) */
    PyConfig config;
    py.PyConfig_InitIsolatedConfig(&config);
    config.site_import = 1;
    PyStatus status = py.PyConfig_SetBytesString(&config, &config.program_name, env.executable);
    if (!py.PyStatus_Exception(status))
        status = py.PyConfig_SetBytesString(&config, &config.executable, env.executable);
    if (!py.PyStatus_Exception(status))
        status = py.Py_InitializeFromConfig(&config);
    py.PyConfig_Clear(&config);
    if (py.PyStatus_Exception(status)) {
        report(to, fmi2Error, "%s.fmu: Python %s (%s) does not start: %s%s%s", model_name,
               env.found_version, env.executable, status.func ? status.func : "",
               status.func ? ": " : "", status.err_msg ? status.err_msg : "unknown error");
        return 0;
    }
    /* the GIL goes back; pythonfmu takes it with PyGILState_Ensure per call */
    py.PyEval_SaveThread();
    python_ready = 1;
    return 1;
}

/* Inside the interpreter: the modules import and the slave script runs, and
 * the refusal channel is agreed on. Sets `problem` to a sentence, or None. */
static const char CHECK_SCRIPT[] =
    "import os, sys\n"
    "problem = None\n"
    "def _check():\n"
    "    if '%d.%d' % sys.version_info[:2] != version:\n"
    "        return ('it was built for Python %s, and this process runs Python %s (%s)'\n"
    "                % (version, sys.version.split()[0], sys.executable))\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "    missing = []\n"
    "    for name in requires.split():\n"
    "        try:\n"
    "            __import__(name)\n"
    "        except Exception as exc:\n"
    "            missing.append('%s (%s: %s)' % (name, type(exc).__name__, exc))\n"
    "    if missing:\n"
    "        return ('the Python at %s (%s) cannot import %s; install %s there, or set '\n"
    "                'VRCOSIM_FMU_PYTHON to a Python %s executable that has them'\n"
    "                % (sys.executable, sys.version.split()[0], '; '.join(missing),\n"
    "                   ' '.join(m.split()[0] for m in missing), version))\n"
    "    with open(os.path.join(resources, 'slavemodule.txt')) as f:\n"
    "        module = f.readline().strip()\n"
    "    path = os.path.join(resources, module + '.py')\n"
    "    with open(path) as f:\n"
    "        exec(compile(f.read(), path, 'exec'), {'__name__': module})\n"
    "    import fmu_src.common\n"
    "    global channel\n"
    "    channel = fmu_src.common.refusal_channel(channel)\n"
    "try:\n"
    "    problem = _check()\n"
    "except BaseException as exc:\n"
    "    problem = 'its slave script fails: %s: %s' % (type(exc).__name__, exc)\n";

static int check_environment(const char *resources, const Environment *env, const Reporter *to)
{
    PyGILState_STATE gil = py.PyGILState_Ensure();
    int ok = 0;
    PyObject *scope = py.PyDict_New();
    PyObject *values[4] = {py.PyUnicode_DecodeFSDefault(resources),
                           py.PyUnicode_FromString(env->version),
                           py.PyUnicode_FromString(env->requires),
                           py.PyLong_FromVoidPtr(&own_channel)};
    const char *names[4] = {"resources", "version", "requires", "channel"};
    for (int i = 0; i < 4; ++i) {
        if (scope && values[i])
            py.PyDict_SetItemString(scope, names[i], values[i]);
        if (values[i])
            py.Py_DecRef(values[i]);
    }
    PyObject *result = scope ? py.PyRun_StringFlags(CHECK_SCRIPT, Py_file_input, scope, scope, NULL) : NULL;
    if (!result) {
        py.PyErr_Clear();
        report(to, fmi2Error, "%s.fmu: the environment check could not run", model_name);
    } else {
        py.Py_DecRef(result);
        PyObject *problem = py.PyDict_GetItemString(scope, "problem");   /* borrowed */
        const char *text = problem ? py.PyUnicode_AsUTF8(problem) : NULL;
        if (text) {
            report(to, fmi2Error, "%s.fmu cannot start: %s", model_name, text);
        } else {
            PyObject *agreed = py.PyDict_GetItemString(scope, "channel");
            void *address = agreed ? py.PyLong_AsVoidPtr(agreed) : NULL;
            if (address)
                channel = (RefusalChannel *)address;
            ok = 1;
        }
        py.PyErr_Clear();
    }
    if (scope)
        py.Py_DecRef(scope);
    py.PyGILState_Release(gil);
    return ok;
}

/* pythonfmu 0.7.0's findClass() ends with Py_DECREF of the slave module's
 * dictionary, which PyModule_GetDict only lent it: every instantiation takes
 * away one reference that nobody owned. The dictionary's count then falls
 * below the number of objects that hold it (the slave's functions), so it
 * can be freed while they still point to it. The loader gives the reference
 * back after each instantiation (an owned reference nobody will drop: the
 * dictionary lives as long as the process, as an imported module does). */
static const char FIND_MODULE_DICT_SCRIPT[] =
    "import sys\n"
    "module = sys.modules.get(name)\n"
    "if module is not None:\n"
    "    target = module.__dict__\n";

static void give_back_module_reference(const char *resources)
{
    char path[PATH_MAX + 32], name[256] = "";
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    FILE *f = fopen(path, "r");
    if (f) {
        if (fgets(name, sizeof name, f))
            name[strcspn(name, "\r\n")] = 0;
        fclose(f);
    }
    if (!name[0])
        return;
    PyGILState_STATE gil = py.PyGILState_Ensure();
    PyObject *scope = py.PyDict_New();
    PyObject *text = py.PyUnicode_FromString(name);
    if (scope && text && py.PyDict_SetItemString(scope, "name", text) == 0) {
        PyObject *result = py.PyRun_StringFlags(FIND_MODULE_DICT_SCRIPT, Py_file_input, scope,
                                                scope, NULL);
        PyObject *target = result ? py.PyDict_GetItemString(scope, "target") : NULL;
        if (target)
            py.Py_IncRef(target);
        if (result)
            py.Py_DecRef(result);
    }
    if (text)
        py.Py_DecRef(text);
    if (scope)
        py.Py_DecRef(scope);
    py.PyErr_Clear();
    py.PyGILState_Release(gil);
}

/* -- pythonfmu's binary --------------------------------------------------- */
#define FMI_FUNCTIONS(X)                                                                       \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n,             \
                                        const fmi2String categories[]))                       \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolerance_defined,        \
                                        fmi2Real tolerance, fmi2Real start_time,               \
                                        fmi2Boolean stop_time_defined, fmi2Real stop_time))    \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c))                              \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c))                               \
    X(fmi2Status, fmi2Terminate, (fmi2Component c))                                            \
    X(fmi2Status, fmi2Reset, (fmi2Component c))                                                \
    X(fmi2Status, fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                                fmi2Real value[]))                                            \
    X(fmi2Status, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                                   fmi2Integer value[]))                                      \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                                   fmi2Boolean value[]))                                      \
    X(fmi2Status, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,    \
                                  fmi2String value[]))                                        \
    X(fmi2Status, fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                                const fmi2Real value[]))                                      \
    X(fmi2Status, fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                                   const fmi2Integer value[]))                                \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                                   const fmi2Boolean value[]))                                \
    X(fmi2Status, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,    \
                                  const fmi2String value[]))                                  \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state))                     \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state))                      \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state))                    \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state,            \
                                               size_t *size))                                 \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state,                 \
                                          fmi2Byte bytes[], size_t size))                     \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[],           \
                                            size_t size, fmi2FMUstate *state))                \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component c,                              \
                                                 const fmi2ValueReference unknown[], size_t nu, \
                                                 const fmi2ValueReference known[], size_t nk,  \
                                                 const fmi2Real dv_known[],                    \
                                                 fmi2Real dv_unknown[]))                       \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], \
                                                size_t n, const fmi2Integer order[],           \
                                                const fmi2Real value[]))                       \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component c,                              \
                                                 const fmi2ValueReference vr[], size_t n,      \
                                                 const fmi2Integer order[], fmi2Real value[])) \
    X(fmi2Status, fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h,                        \
                               fmi2Boolean no_set_prior))                                     \
    X(fmi2Status, fmi2CancelStep, (fmi2Component c))                                           \
    X(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value)) \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s,                 \
                                      fmi2Real *value))                                       \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s,              \
                                         fmi2Integer *value))                                 \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s,              \
                                         fmi2Boolean *value))                                 \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s,               \
                                        fmi2String *value))

typedef fmi2Component (*InstantiateFunction)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean,
                                             fmi2Boolean);
typedef void (*FreeInstanceFunction)(fmi2Component);

static struct {
    InstantiateFunction fmi2Instantiate;
    FreeInstanceFunction fmi2FreeInstance;
    void (*finalizePythonInterpreter)(void); /* pythonfmu's; NULL if it has none */
#define DECLARE(ret, name, params) ret(*name) params;
    FMI_FUNCTIONS(DECLARE)
#undef DECLARE
} slave;
static int slave_loaded;

static int load_slave_library(const Reporter *to)
{
    if (slave_loaded)
        return 1;
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/%s.pythonfmu.so", binaries_dir, model_name);
    /* never unloaded: the interpreter keeps objects made through it */
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!lib) {
        report(to, fmi2Error, "%s.fmu: cannot load %s: %s", model_name, path, dlerror());
        return 0;
    }
#define RESOLVE(ret, name, params)                                                      \
    slave.name = (ret(*) params)dlsym(lib, #name);                                      \
    if (!slave.name) {                                                                  \
        report(to, fmi2Error, "%s.fmu: %s has no %s", model_name, path, #name);         \
        return 0;                                                                       \
    }
    RESOLVE(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean,
                                             fmi2Boolean))
    RESOLVE(void, fmi2FreeInstance, (fmi2Component))
    FMI_FUNCTIONS(RESOLVE)
#undef RESOLVE
    slave.finalizePythonInterpreter = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    slave_loaded = 1;
    return 1;
}

/* -- the signal window ---------------------------------------------------- */
/* A slave's inputs and outputs live in one float64 array, inputs first, at
 * consecutive value references (fmu_src/common.py, ModelSlave). The slave
 * offers the loader that array, and a method that runs doStep, in a window
 * (fmu_src.common.SignalWindow; the two layouts are the same). Then
 * fmi2GetReal and fmi2SetReal of signals are copies here, with no Python at
 * all, and fmi2DoStep is one Python call: the slave's own methods, without
 * pythonfmu's C++ bridge (some 5 to 9 us a call, a few us of Python work
 * behind it). The slave keeps `ready` at 0 while a getReal must run Python
 * (in initialization mode an output read starts the model); setReal of
 * inputs only ever stores the values, as the slave's set_real does. */
typedef struct {
    int version;                        /* WINDOW_VERSION */
    int ready;                          /* getReal of signals may be served here */
    double *signals;                    /* inputs, then outputs */
    unsigned int first;                 /* value reference of signals[0] */
    unsigned int inputs;                /* signals[0 .. inputs) are inputs */
    unsigned int count;                 /* signals in all */
    double time, step;                  /* doStep's arguments, for `do_step` */
    PyObject *do_step;                  /* () -> int: 1 discarded, | 2 messages wait */
} SignalWindow;

#define WINDOW_VERSION 1

/* -- instances ------------------------------------------------------------ */
typedef struct {
    fmi2Component inner;                /* pythonfmu's component */
    fmi2CallbackFunctions host;         /* the host's callbacks, copied */
    fmi2CallbackFunctions to_loader;    /* what pythonfmu gets: logs come here */
    char *instance_name;
    int logging_on;                     /* the host's loggingOn / fmi2SetDebugLogging */
    SignalWindow *window;               /* NULL: every call goes through pythonfmu */
    /* with a window, doStep does not reach pythonfmu, which would keep these */
    fmi2Real last_successful_time;
    int wants_to_terminate;
} Instance;

static int channel_has_offers(void) { return channel->magic == CHANNEL_MAGIC; }

/* The window the slave offered while it was made (fmi2Instantiate, or
 * fmi2Reset, which makes pythonfmu build a new slave object), if any: the
 * loader holds a reference to its do_step method, which keeps the slave and
 * its array alive until the window is dropped. */
static void take_window(Instance *self)
{
    SignalWindow *window = channel_has_offers() ? channel->take_offer() : NULL;
    if (window && (window->version != WINDOW_VERSION || !window->signals || !window->do_step))
        window = NULL;
    if (window) {
        PyGILState_STATE gil = py.PyGILState_Ensure();
        py.Py_IncRef(window->do_step);
        py.PyGILState_Release(gil);
    }
    self->window = window;
}

static void drop_window(Instance *self)
{
    SignalWindow *window = self->window;
    self->window = NULL;
    if (window) {
        PyGILState_STATE gil = py.PyGILState_Ensure();
        py.Py_DecRef(window->do_step);
        py.PyGILState_Release(gil);
    }
}

/* Whether every reference of vr[0 .. n) is one of the window's first
 * `limit` signals (n > 0). */
static int window_covers(const SignalWindow *window, const fmi2ValueReference vr[], size_t n,
                         unsigned int limit)
{
    if (!n || !vr)
        return 0;
    for (size_t i = 0; i < n; ++i)
        if (vr[i] - window->first >= limit)     /* unsigned: below `first` too */
            return 0;
    return 1;
}

static void log_from_slave(fmi2ComponentEnvironment environment, fmi2String name,
                           fmi2Status status, fmi2String category, fmi2String format, ...)
{
    Instance *self = (Instance *)environment;
    if (!self || !self->host.logger || (status < fmi2Warning && !self->logging_on))
        return;
    /* pythonfmu passes the message as the format, unexpanded: it is text */
    host_log(&self->host, name ? name : self->instance_name, status,
             category ? category : "logAll", format ? format : "");
}

/* The status the host gets: fmi2Error when the slave refused the call. */
static fmi2Status finish(Instance *self, fmi2Status status)
{
    char text[MESSAGE_MAX];
    if (!channel->take(text, sizeof text))
        return status;
    if (self->host.logger)
        host_log(&self->host, self->instance_name, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instance_name, fmi2Type type, fmi2String guid,
                                     fmi2String resource_location,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean logging_on)
{
    Reporter to = {functions, instance_name ? instance_name : model_name};
    char resources[PATH_MAX];
    Environment env;
    memset(&env, 0, sizeof env);
    pthread_mutex_lock(&start_lock);
    locate_self();
    int ok = resources_path(resource_location, resources, sizeof resources);
    if (!ok)
        report(&to, fmi2Error, "%s.fmu: no resource location (fmuResourceLocation is %s)",
               model_name, resource_location ? resource_location : "NULL");
    ok = ok && read_environment(resources, &env, &to) && start_python(resources, &env, &to) &&
         check_environment(resources, &env, &to) && load_slave_library(&to);
    pthread_mutex_unlock(&start_lock);
    if (!ok)
        return NULL;
    Instance *self = calloc(1, sizeof *self);
    if (!self) {
        report(&to, fmi2Fatal, "%s.fmu: out of memory", model_name);
        return NULL;
    }
    if (functions)
        self->host = *functions;
    self->to_loader = self->host;
    self->to_loader.logger = log_from_slave;
    self->to_loader.componentEnvironment = self;
    self->instance_name = strdup(instance_name ? instance_name : model_name);
    self->logging_on = logging_on;
    channel->take(NULL, 0);
    /* pythonfmu 0.7.0 holds its PyState in a std::shared_ptr at namespace
     * scope and also resets that pointer from an __attribute__((destructor))
     * function. Its library is never unloaded, so both run at exit(): the
     * shared_ptr's destructor (an atexit handler) frees the control block,
     * then _dl_fini calls the destructor function, whose reset decrements
     * the use count inside the freed block (valgrind: an invalid access in
     * finalizePythonInterpreter, 8 bytes into a freed block of 128 bytes
     * allocated in createInstance). When glibc has put that chunk in a bin,
     * the decrement breaks its links, and a later free() aborts with
     * "corrupted double-linked list" (in a Python host about 1 run in 3 with
     * the numba kernel). Here the PyState does nothing: the interpreter runs
     * before pythonfmu is called, so the PyState's thread finds it running
     * and returns at once, with nothing to finalize. So the loader empties
     * the pointer (joining that finished thread) right after each
     * instantiation, through pythonfmu's own finalizePythonInterpreter(),
     * under the lock so that no other instantiation is in createInstance
     * meanwhile; at exit there is no control block left to touch. Its
     * findClass() reference error is mended in the same locked region. */
    pthread_mutex_lock(&start_lock);
    /* pythonfmu logs only with logging on: it always logs here, and the
     * filter above applies the host's choice */
    if (channel_has_offers())
        channel->take_offer();          /* none may be left over from elsewhere */
    self->inner = slave.fmi2Instantiate(self->instance_name, type, guid, resource_location,
                                        &self->to_loader, visible, 1);
    if (self->inner)
        take_window(self);
    if (slave.finalizePythonInterpreter)
        slave.finalizePythonInterpreter();
    give_back_module_reference(resources);
    pthread_mutex_unlock(&start_lock);
    char text[MESSAGE_MAX];
    if (channel->take(text, sizeof text))
        report(&to, fmi2Error, "%s", text);
    if (!self->inner) {
        free(self->instance_name);
        free(self);
        return NULL;
    }
    return self;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *self = (Instance *)c;
    if (!self)
        return;
    slave.fmi2FreeInstance(self->inner);
    drop_window(self);
    free(self->instance_name);
    free(self);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[])
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    self->logging_on = on;
    (void)n;
    (void)categories;
    return fmi2OK;
}

/* A forwarded call: ``refused`` is evaluated first and, when true, has
 * already reported why the call cannot reach pythonfmu. */
#define FORWARD_UNLESS(refused, ret, name, params, ...)                   \
    EXPORT ret name params                                                \
    {                                                                     \
        Instance *self = (Instance *)c;                                   \
        if (!self || (refused))                                           \
            return fmi2Error;                                             \
        channel->take(NULL, 0);                                           \
        return finish(self, slave.name(self->inner, ##__VA_ARGS__));      \
    }
#define FORWARD(...) FORWARD_UNLESS(0, __VA_ARGS__)

FORWARD(fmi2Status, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolerance_defined,
        fmi2Real tolerance, fmi2Real start_time, fmi2Boolean stop_time_defined,
        fmi2Real stop_time), tolerance_defined, tolerance, start_time, stop_time_defined,
        stop_time)
FORWARD(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c))
FORWARD(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c))
FORWARD(fmi2Status, fmi2Terminate, (fmi2Component c))
FORWARD(fmi2Status, fmi2CancelStep, (fmi2Component c))

/* pythonfmu's reset builds a new slave object, which offers a new window. */
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    drop_window(self);
    if (channel_has_offers())
        channel->take_offer();
    channel->take(NULL, 0);
    fmi2Status status = finish(self, slave.fmi2Reset(self->inner));
    take_window(self);
    self->last_successful_time = 0.0;
    self->wants_to_terminate = 0;
    return status;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[])
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    const SignalWindow *window = self->window;
    if (window && window->ready && value && window_covers(window, vr, n, window->count)) {
        for (size_t i = 0; i < n; ++i)
            value[i] = window->signals[vr[i] - window->first];
        return fmi2OK;
    }
    channel->take(NULL, 0);
    return finish(self, slave.fmi2GetReal(self->inner, vr, n, value));
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[])
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    const SignalWindow *window = self->window;
    if (window && value && window_covers(window, vr, n, window->inputs)) {
        for (size_t i = 0; i < n; ++i)
            window->signals[vr[i] - window->first] = value[i];
        return fmi2OK;
    }
    channel->take(NULL, 0);
    return finish(self, slave.fmi2SetReal(self->inner, vr, n, value));
}
FORWARD(fmi2Status, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        fmi2Integer value[]), vr, n, value)
FORWARD(fmi2Status, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        fmi2Boolean value[]), vr, n, value)
FORWARD(fmi2Status, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        fmi2String value[]), vr, n, value)
FORWARD(fmi2Status, fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer value[]), vr, n, value)
FORWARD(fmi2Status, fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Boolean value[]), vr, n, value)
FORWARD(fmi2Status, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2String value[]), vr, n, value)
FORWARD(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), state)

/* pythonfmu takes a state pointer for a Python object: NULL (what a refused
 * deserialization leaves, or a host's own mistake) must not reach it. */
static int refuse_null_state(Instance *self, const char *call, const void *state)
{
    if (state)
        return 0;
    if (self->host.logger)
        host_log(&self->host, self->instance_name, fmi2Error, "logStatusError",
                 call);
    return 1;
}

#define FORWARD_STATE(name, params, ...)                                  \
    FORWARD_UNLESS(refuse_null_state(self, #name ": the FMU state is NULL", state), \
                   fmi2Status, name, params, __VA_ARGS__)

FORWARD_STATE(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state), state)
FORWARD_STATE(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state,
              size_t *size), state, size)
FORWARD_STATE(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state,
              fmi2Byte bytes[], size_t size), state, bytes, size)

/* Freeing no state is nothing to do (FMI 2.0 sets *state to NULL). */
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    if (!state || !*state)
        return fmi2OK;
    channel->take(NULL, 0);
    fmi2Status status = finish(self, slave.fmi2FreeFMUstate(self->inner, state));
    *state = NULL;
    return status;
}
FORWARD(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component c,
        const fmi2ValueReference unknown[], size_t nu, const fmi2ValueReference known[],
        size_t nk, const fmi2Real dv_known[], fmi2Real dv_unknown[]), unknown, nu, known, nk,
        dv_known, dv_unknown)
FORWARD(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
        const fmi2Real value[]), vr, n, order, value)
FORWARD(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real value[]),
        vr, n, order, value)
/* An exception that left the slave's do_step (it catches every Exception,
 * so: KeyboardInterrupt, SystemExit, MemoryError), reported as pythonfmu
 * reports one (master/cosim/slaves.py reads that form) and cleared. Called
 * with the GIL held. */
static void report_exception(Instance *self)
{
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    py.PyErr_Fetch(&type, &value, &traceback);
    PyObject *repr = value ? py.PyObject_Repr(value) : NULL;
    const char *text = repr ? py.PyUnicode_AsUTF8(repr) : NULL;
    char message[MESSAGE_MAX];
    snprintf(message, sizeof message,
             "Fatal py exception encountered: [doStep] PyObject_CallMethod\n%s",
             text ? text : "unknown error");
    py.PyErr_Clear();
    if (repr)
        py.Py_DecRef(repr);
    if (type)
        py.Py_DecRef(type);
    if (value)
        py.Py_DecRef(value);
    if (traceback)
        py.Py_DecRef(traceback);
    if (self->host.logger)
        host_log(&self->host, self->instance_name, fmi2Fatal, "logStatusFatal", message);
}

/* With a window: the slave's do_step called here (the same method that
 * pythonfmu calls, with the same result: fmi2OK, or fmi2Discard when it
 * returns False), and its messages forwarded by pythonfmu afterwards. */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior)
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    channel->take(NULL, 0);
    SignalWindow *window = self->window;
    if (!window)
        return finish(self, slave.fmi2DoStep(self->inner, t, h, no_set_prior));
    PyGILState_STATE gil = py.PyGILState_Ensure();
    window->time = t;
    window->step = h;
    PyObject *result = py.PyObject_CallNoArgs(window->do_step);
    long code = -1;
    if (result) {
        code = py.PyLong_AsLong(result);
        py.Py_DecRef(result);
    }
    if (code < 0)
        report_exception(self);
    py.PyGILState_Release(gil);
    if (code < 0)
        return finish(self, fmi2Fatal);
    if (code & 2)
        /* an empty getReal: pythonfmu forwards the slave's queued messages
         * after every call it makes */
        slave.fmi2GetReal(self->inner, NULL, 0, NULL);
    if (code & 1) {
        self->last_successful_time = t;
        self->wants_to_terminate = 1;
        return finish(self, fmi2Discard);
    }
    self->last_successful_time = t + h;
    return finish(self, fmi2OK);
}

FORWARD(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s,
        fmi2Status *value), s, value)

/* With a window these are the loader's (pythonfmu's answers, from what its
 * fmi2DoStep would have recorded). */
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    if (self->window && s == fmi2LastSuccessfulTime && value) {
        *value = self->last_successful_time;
        return fmi2OK;
    }
    channel->take(NULL, 0);
    return finish(self, slave.fmi2GetRealStatus(self->inner, s, value));
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                       fmi2Boolean *value)
{
    Instance *self = (Instance *)c;
    if (!self)
        return fmi2Error;
    if (self->window && s == fmi2Terminated && value) {
        *value = self->wants_to_terminate;
        return fmi2OK;
    }
    channel->take(NULL, 0);
    return finish(self, slave.fmi2GetBooleanStatus(self->inner, s, value));
}

FORWARD(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s,
        fmi2Integer *value), s, value)
FORWARD(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s,
        fmi2String *value), s, value)

/* A refused deserialization leaves no state behind. */
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state)
{
    Instance *self = (Instance *)c;
    if (!self || !state)
        return fmi2Error;
    channel->take(NULL, 0);
    fmi2Status status = finish(self, slave.fmi2DeSerializeFMUstate(self->inner, bytes, size,
                                                                   state));
    if (status == fmi2Error && *state) {
        slave.fmi2FreeFMUstate(self->inner, state);
        *state = NULL;
    }
    return status;
}
