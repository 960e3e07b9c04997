"""The update's precision by the CPU's capability: bf16 only where the CPU computes it natively
(AMX or AVX512_BF16), float32 elsewhere; the choice on real CPUs' flag sets, and what a run logs
and saves about it."""

from __future__ import annotations

import json
import logging

import pytest

from ballplate.cpu import choose_precision, cpu_info, describe, native_bf16, parse_cpuinfo
from ballplate.training.cli import main
from ballplate.training.config import SACConfig
from ballplate.training.trainer import Trainer, resolve_precision
from tests.training.conftest import tiny_config

# The start of /proc/cpuinfo on the project's 2-core AMD EPYC (Zen 3, AVX2, no AVX-512).
EPYC_ZEN3_CPUINFO = (
    "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\n"
    "model name\t: AMD EPYC\nstepping\t: 1\nmicrocode\t: 0x1000065\ncpu MHz\t\t: 2445.412\n"
    "flags\t\t: fpu de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx "
    "fxsr sse sse2 ht syscall nx mmxext fxsr_opt pdpe1gb rdtscp lm constant_tsc rep_good nopl "
    "xtopology nonstop_tsc cpuid extd_apicid tsc_known_freq pni pclmulqdq ssse3 fma cx16 pcid "
    "sse4_1 sse4_2 x2apic movbe popcnt tsc_deadline_timer aes xsave avx f16c rdrand hypervisor "
    "lahf_lm cmp_legacy cr8_legacy abm sse4a misalignsse 3dnowprefetch osvw topoext ssbd ibrs "
    "ibpb stibp vmmcall fsgsbase tsc_adjust bmi1 avx2 smep bmi2 erms invpcid rdseed adx smap "
    "clflushopt clwb sha_ni xsaveopt xsavec xgetbv1 xsaves clzero xsaveerptr wbnoinvd arat "
    "umip pku ospke vaes vpclmulqdq rdpid fsrm\n"
    "bugs\t\t: sysret_ss_attrs spectre_v1 spectre_v2 spec_store_bypass srso\n\n"
    "processor\t: 1\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu\n")

# lscpu flags of an Intel Xeon Sapphire Rapids VM under KVM (AVX-512, AVX512_BF16 and AMX).
SAPPHIRE_RAPIDS = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr "
    "sse sse2 ss ht syscall nx pdpe1gb rdtscp lm constant_tsc arch_perfmon rep_good nopl "
    "xtopology nonstop_tsc cpuid aperfmperf tsc_known_freq pni pclmulqdq monitor vmx ssse3 fma "
    "cx16 pdcm pcid sse4_1 sse4_2 x2apic movbe popcnt tsc_deadline_timer aes xsave avx f16c "
    "rdrand hypervisor lahf_lm abm 3dnowprefetch cpuid_fault ssbd ibrs ibpb stibp ibrs_enhanced "
    "tpr_shadow flexpriority ept vpid ept_ad fsgsbase tsc_adjust bmi1 avx2 smep bmi2 erms "
    "invpcid avx512f avx512dq rdseed adx smap avx512ifma clflushopt clwb avx512cd sha_ni "
    "avx512bw avx512vl xsaveopt xsavec xgetbv1 xsaves avx_vnni avx512_bf16 wbnoinvd ida arat "
    "vnmi avx512vbmi umip pku ospke waitpkg avx512_vbmi2 gfni vaes vpclmulqdq avx512_vnni "
    "avx512_bitalg tme avx512_vpopcntdq rdpid bus_lock_detect cldemote movdiri movdir64b "
    "md_clear serialize amx_bf16 avx512_fp16 amx_tile amx_int8 flush_l1d arch_capabilities")

# lscpu flags of an AMD EPYC Zen 4 (AVX-512 with AVX512_BF16, no AMX).
EPYC_ZEN4 = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr "
    "sse sse2 ht syscall nx mmxext fxsr_opt pdpe1gb rdtscp lm constant_tsc rep_good amd_lbr_v2 "
    "nopl xtopology nonstop_tsc cpuid extd_apicid aperfmperf rapl pni pclmulqdq monitor ssse3 "
    "fma cx16 sse4_1 sse4_2 x2apic movbe popcnt aes xsave avx f16c rdrand lahf_lm cmp_legacy "
    "svm extapic cr8_legacy abm sse4a misalignsse 3dnowprefetch osvw ibs skinit wdt tce topoext "
    "perfctr_core perfctr_nb bpext perfctr_llc mwaitx cpuid_fault cpb cat_l3 cdp_l3 hw_pstate "
    "ssbd mba perfmon_v2 ibrs ibpb stibp ibrs_enhanced vmmcall fsgsbase bmi1 avx2 smep bmi2 "
    "erms invpcid cqm rdt_a avx512f avx512dq rdseed adx smap avx512ifma clflushopt clwb "
    "avx512cd sha_ni avx512bw avx512vl xsaveopt xsavec xgetbv1 xsaves cqm_llc cqm_occup_llc "
    "cqm_mbm_total cqm_mbm_local user_shstk avx512_bf16 clzero irperf xsaveerptr rdpru wbnoinvd "
    "cppc arat npt lbrv svm_lock nrip_save tsc_scale vmcb_clean flushbyasid decodeassists "
    "pausefilter pfthreshold avic vgif x2avic v_spec_ctrl vnmi avx512vbmi umip pku ospke "
    "avx512_vbmi2 gfni vaes vpclmulqdq avx512_vnni avx512_bitalg avx512_vpopcntdq rdpid "
    "overflow_recov succor smca fsrm flush_l1d amd_lbr_pmc_freeze")

# The flags line of AWS r5 (Xeon 8259CL, Cascade Lake): AVX-512 without bfloat16.
CASCADE_LAKE = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr "
    "sse sse2 ss ht syscall nx pdpe1gb rdtscp lm constant_tsc rep_good nopl xtopology "
    "nonstop_tsc cpuid aperfmperf tsc_known_freq pni pclmulqdq ssse3 fma cx16 pcid sse4_1 "
    "sse4_2 x2apic movbe popcnt tsc_deadline_timer aes xsave avx f16c rdrand hypervisor lahf_lm "
    "abm 3dnowprefetch cpuid_fault invpcid_single pti fsgsbase tsc_adjust bmi1 avx2 smep bmi2 "
    "erms invpcid mpx avx512f avx512dq rdseed adx smap clflushopt clwb avx512cd avx512bw "
    "avx512vl xsaveopt xsavec xgetbv1 xsaves ida arat pku ospke")

EPYC_ZEN3 = parse_cpuinfo(EPYC_ZEN3_CPUINFO).flags


def test_cpuinfo_gives_the_first_processors_model_vendor_and_flags():
    info = parse_cpuinfo(EPYC_ZEN3_CPUINFO, "x86_64")
    assert (info.model, info.vendor, info.machine) == ("AMD EPYC", "AuthenticAMD", "x86_64")
    assert "avx2" in info.flags and "sse4a" in info.flags and "fpu" in info.flags
    assert info.isa() == {"avx2": True, "fma": True, "avx512f": False, "avx512_bf16": False,
                          "amx_bf16": False, "amx_tile": False}


@pytest.mark.parametrize(("flags", "native"), [
    (EPYC_ZEN3, None), (CASCADE_LAKE.split(), None), (EPYC_ZEN4.split(), "AVX512_BF16"),
    (SAPPHIRE_RAPIDS.split(), "AMX")], ids=["epyc-zen3", "cascade-lake", "epyc-zen4", "spr"])
def test_auto_is_bf16_only_where_the_cpu_computes_it_natively(flags, native):
    choice = choose_precision("auto", "cpu", flags)
    assert native_bf16(flags) == native
    # Of the native ones, only AMX was measured faster than float32 (1.5x).
    assert choice.precision == ("bf16" if native == "AMX" else "float32")
    assert choice.warning is None
    if native is None:
        assert "no native bfloat16 (no AMX, no AVX512_BF16)" in choice.reason
    elif native == "AMX":
        assert "natively (AMX)" in choice.reason
    else:
        assert "natively with AVX512_BF16 but not with AMX" in choice.reason
        forced = choose_precision("bf16", "cpu", flags)
        assert forced.precision == "bf16" and forced.warning is None


def test_a_onednn_cap_below_its_bfloat16_isa_makes_auto_float32():
    spr = SAPPHIRE_RAPIDS.split()
    assert choose_precision("auto", "cpu", spr, "AVX2").precision == "float32"
    assert "capped to AVX2" in choose_precision("auto", "cpu", spr, "AVX2").reason
    assert choose_precision("auto", "cpu", spr, "AVX512_CORE").precision == "float32"
    # Capped below AMX but not below AVX-512 BF16: that one still computes it, and auto keeps
    # to float32 there.
    assert native_bf16(spr, "AVX512_CORE_BF16") == "AVX512_BF16"
    assert choose_precision("auto", "cpu", spr, "AVX512_CORE_BF16").precision == "float32"
    assert "(AMX)" in choose_precision("auto", "cpu", spr, "AVX512_CORE_AMX").reason
    assert "(AMX)" in choose_precision("auto", "cpu", spr, "ALL").reason
    assert choose_precision("auto", "cpu", spr, "NOT_AN_ISA").precision == "float32"


def test_forced_bf16_without_native_support_runs_with_a_warning():
    choice = choose_precision("bf16", "cpu", EPYC_ZEN3)
    assert choice.precision == "bf16"
    assert "about 9x slower than float32" in choice.warning
    assert "precision = \"auto\"" in choice.warning
    assert choose_precision("bf16", "cpu", SAPPHIRE_RAPIDS.split()).warning is None


def test_forced_float32_and_cuda():
    assert choose_precision("float32", "cpu", SAPPHIRE_RAPIDS.split()).precision == "float32"
    assert choose_precision("auto", "cuda", SAPPHIRE_RAPIDS.split()).precision == "float32"
    assert choose_precision("bf16", "cuda", EPYC_ZEN3).precision == "bf16"
    with pytest.raises(ValueError, match=r"precision must be one of auto, bf16, float32"):
        choose_precision("fp16", "cpu", EPYC_ZEN3)


def test_the_config_refuses_an_unknown_precision_and_reads_an_old_runs_switch():
    with pytest.raises(ValueError, match=r"SACConfig\.precision must be one of .*'half'"):
        SACConfig(precision="half")
    assert SACConfig.from_dict({"bf16_matmuls": True}).precision == "bf16"
    assert SACConfig.from_dict({"bf16_matmuls": False}).precision == "float32"
    assert SACConfig().precision == "auto"


def test_a_benchmark_line_names_the_cpu_its_isa_and_the_precision():
    line = describe(parse_cpuinfo(EPYC_ZEN3_CPUINFO, "x86_64"), "AVX2")
    assert line.startswith("CPU: AMD EPYC (AuthenticAMD), x86_64")
    assert "ISA: avx2 fma;" in line and "oneDNN ISA cap: AVX2" in line
    assert "trainer precision: float32 (auto)" in line


def test_a_run_logs_its_precision_and_saves_it_in_its_config(tmp_path, caplog):
    cfg = tiny_config(tmp_path, total_env_steps=240, precision="auto")
    with caplog.at_level(logging.INFO, logger="ballplate.training.trainer"):
        trainer = Trainer(cfg, tmp_path / "tiny")
        assert trainer.run() == 0
    here = resolve_precision("auto", trainer.device)
    assert trainer.precision == here
    assert any(r.getMessage().startswith(f"precision: {here.reason}") for r in caplog.records)
    saved = json.loads((tmp_path / "tiny" / "config.json").read_text())
    assert saved["precision"] == "auto"
    assert saved["resolved"]["precision"] == here.precision
    assert saved["resolved"]["cpu"]["model"] == cpu_info().model
    # The saved config reads back (a resume), the resolved part left out.
    assert SACConfig.from_dict(saved) == cfg


def test_ballplate_train_warns_when_bf16_is_forced_where_it_is_emulated(tmp_path, caplog,
                                                                        monkeypatch):
    # Capping oneDNN below its bfloat16 ISA takes native bfloat16 away on any CPU.
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    with caplog.at_level(logging.INFO, logger="ballplate.training.trainer"):
        code = main(["--env-preset", "nominal", "--num-envs", "2", "--total-env-steps", "120",
                     "--learning-starts", "100", "--buffer-size", "1000", "--batch-size", "16",
                     "--hidden-sizes", "16,16", "--no-compile", "--eval-interval-steps", "0",
                     "--checkpoint-interval-steps", "0", "--runs-dir", str(tmp_path),
                     "--run-name", "forced", "--precision", "bf16", "--device", "cpu"])
    assert code == 0
    lines = [r.getMessage() for r in caplog.records]
    # (the reason names the cap on a CPU with bfloat16 flags, their absence elsewhere)
    assert any(line.startswith("precision: bf16 as the config asks, emulated: ")
               for line in lines), lines
    assert any(line.startswith("warning: precision bf16 was asked for") and "9x slower" in line
               for line in lines), lines
