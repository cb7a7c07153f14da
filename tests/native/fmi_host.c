/* A minimal FMI 2.0 co-simulation host in C, for the tests: it loads an
 * unzipped FMU's binary with dlopen, as a C/C++ tool chain does, with nothing
 * of Python in the process.
 *
 *   fmi_host UNZIPDIR MODEL STEPS H [i:VR=VALUE | r:VR=VALUE | b:VR=0|1 | o:VR] ...
 *
 * i: / r: / b: set an Integer / Real / Boolean parameter before initialization; o: reads a
 * Real after every step. Prints "t,value,value..." per step on stdout and the
 * FMU's log on stderr; exits 0 when every call returned fmi2OK. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *Component;
typedef void (*Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Logger logger;
    void *(*allocate)(size_t, size_t);
    void (*free)(void *);
    void *step_finished;
    void *environment;
} Callbacks;

static void log_message(void *env, const char *name, int status, const char *category,
                        const char *format, ...)
{
    va_list args;
    va_start(args, format);
    fprintf(stderr, "[%s status %d %s] ", name ? name : "?", status, category ? category : "");
    vfprintf(stderr, format, args);
    fputc('\n', stderr);
    va_end(args);
    (void)env;
}

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "fmi_host: no %s: %s\n", name, dlerror());
        exit(3);
    }
    return f;
}

#define CHECK(call)                                                     \
    do {                                                                \
        int status_ = (call);                                           \
        if (status_ != 0) {                                             \
            fprintf(stderr, "fmi_host: %s returned %d\n", #call, status_); \
            return 1;                                                   \
        }                                                               \
    } while (0)

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: fmi_host UNZIPDIR MODEL STEPS H [i:VR=V|r:VR=V|b:VR=0|1|o:VR]...\n");
        return 2;
    }
    const char *dir = argv[1], *model = argv[2];
    int steps = atoi(argv[3]);
    double h = atof(argv[4]);
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmi_host: dlopen %s: %s\n", path, dlerror());
        return 3;
    }
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *,
                             int, int) = symbol(lib, "fmi2Instantiate");
    int (*setup)(Component, int, double, double, int, double) = symbol(lib, "fmi2SetupExperiment");
    int (*enter)(Component) = symbol(lib, "fmi2EnterInitializationMode");
    int (*leave)(Component) = symbol(lib, "fmi2ExitInitializationMode");
    int (*set_real)(Component, const unsigned *, size_t, const double *) = symbol(lib, "fmi2SetReal");
    int (*set_integer)(Component, const unsigned *, size_t, const int *) =
        symbol(lib, "fmi2SetInteger");
    int (*set_boolean)(Component, const unsigned *, size_t, const int *) =
        symbol(lib, "fmi2SetBoolean");
    int (*get_real)(Component, const unsigned *, size_t, double *) = symbol(lib, "fmi2GetReal");
    int (*do_step)(Component, double, double, int) = symbol(lib, "fmi2DoStep");
    int (*terminate)(Component) = symbol(lib, "fmi2Terminate");
    void (*free_instance)(Component) = symbol(lib, "fmi2FreeInstance");

    Callbacks callbacks = {log_message, calloc, free, NULL, NULL};
    Component c = instantiate(model, 1, "", resources, &callbacks, 0, 0);
    if (!c) {
        fprintf(stderr, "fmi_host: fmi2Instantiate returned NULL\n");
        return 4;
    }
    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0));
    unsigned outputs[64];
    size_t n_out = 0;
    for (int i = 5; i < argc; ++i) {
        unsigned vr = (unsigned)strtoul(argv[i] + 2, NULL, 10);
        const char *value = strchr(argv[i], '=');
        if (argv[i][0] == 'i' && value) {
            int v = atoi(value + 1);
            CHECK(set_integer(c, &vr, 1, &v));
        } else if (argv[i][0] == 'b' && value) {
            int v = atoi(value + 1) != 0;
            CHECK(set_boolean(c, &vr, 1, &v));
        } else if (argv[i][0] == 'r' && value) {
            double v = atof(value + 1);
            CHECK(set_real(c, &vr, 1, &v));
        } else if (argv[i][0] == 'o' && n_out < 64) {
            outputs[n_out++] = vr;
        }
    }
    CHECK(enter(c));
    CHECK(leave(c));
    double values[64];
    for (int k = 0; k < steps; ++k) {
        CHECK(do_step(c, k * h, h, 1));
        CHECK(get_real(c, outputs, n_out, values));
        printf("%.17g", (k + 1) * h);
        for (size_t j = 0; j < n_out; ++j)
            printf(",%.17g", values[j]);
        printf("\n");
    }
    CHECK(terminate(c));
    free_instance(c);
    return 0;
}
