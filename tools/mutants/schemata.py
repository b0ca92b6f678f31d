#!/usr/bin/env python3
"""Mutation schemata (Untch, Offutt & Harrold 1993): every mutation of mutations.json compiled
into one build, each guarded by `crate::mutant_on("mNN")` (env SINFONIA_MUTANT), so that the
whole table needs one build per tree instead of one per mutation.

Each site: (id, file, ctx, expr, new_expr, kind). `ctx` is unique in the file and holds `expr`
once; the mutated program is the file with `expr` replaced by `new_expr` inside ctx, which is
the text mutation of mutations.json (same old -> new inside the span). kind "e" wraps as an
expression `(if on { NEW } else { OLD })`, "s" as a statement / block tail `if on { NEW } else
{ OLD }`. The three `const` mutations (m10, m32, m36) cannot be guarded at run time without
changing what they mutate; they stay text mutations, rebuilt one at a time.

usage: schemata.py REPO apply      (writes the guarded sources and lib.rs's mutant_on)
       schemata.py REPO check      (prints each site's line)"""
import sys, os
P = 'src/inference/'
S = [
 ('m01', P+'model/priors.rs', None, '-x.ln() - (max / min).ln().ln()', '-x.ln() - (max - min).ln()', 'e'),
 ('m02', P+'model/priors.rs', None, '-0.5 * z * z - (sigma * (2.0 * PI).sqrt() * mass).ln()', '-0.5 * z * z - (sigma * (2.0 * PI).sqrt()).ln()', 'e'),
 ('m03', P+'model/priors.rs', 'Prior::Normal { sigma, .. } => 1.0 / (sigma * sigma),', '1.0 / (sigma * sigma)', '1.0 / sigma', 'e'),
 ('m04', P+'stats/special.rs', None, '(1.48851587 + t * (-0.82215223 + t * 0.17087277))', '(1.48815587 + t * (-0.82215223 + t * 0.17087277))', 'e'),
 ('m05', P+'stats/pp.rs', None, '((i + 1) as f64 / n - v).max(v - i as f64 / n)', '(i + 1) as f64 / n - v', 'e'),
 ('m06', P+'stats/pp.rs', None, 'hm[(m - 1) * m + i] -= h.powi((m - i) as i32);', 'hm[(m - 1) * m + i] -= h.powi((m - i - 1) as i32);', 's'),
 ('m07', P+'stats/pp.rs', None, '(0.5 * (1.0 - level), 0.5 * (1.0 + level))', '(1.0 - level, 0.5 * (1.0 + level))', 'e'),
 ('m08', P+'stats/pp.rs', None, 'for i in 1..ps.len() {\n        term *= h / i as f64;\n        s += term;\n    }', 'for i in 1..=ps.len() {\n        term *= h / i as f64;\n        s += term;\n    }', 's'),
 ('m09', P+'stats/pp.rs', None, 'if i == 0 || i == n {\n                1.0\n            } else if i % 2 == 1 {\n                4.0\n            } else {\n                2.0\n            }', 'if i == 0 || i == n {\n                1.0\n            } else if i % 2 == 1 {\n                2.0\n            } else {\n                4.0\n            }', 'e'),
 ('m11', P+'sampling/autocorr.rs', None, 'mean_acf.iter_mut().for_each(|v| *v /= k);', 'mean_acf.iter_mut().for_each(|v| *v /= k - 1.0);', 's'),
 ('m12', P+'sampling/autocorr.rs', None, 'm as f64 >= c * tau', 'm as f64 >= c * tau + 1.0', 'e'),
 ('m13', P+'sampling/ensemble.rs', None, '(nw * kept) as f64 / t', '(nw * n) as f64 / t', 'e'),
 ('m14', P+'sampling/ensemble.rs', None, '(d as f64 - 1.0) * z.ln()', '(d as f64) * z.ln()', 'e'),
 ('m15', P+'sampling/ensemble.rs', None, 'xk + z * (xj - xk)', 'xj + z * (xk - xj)', 'e'),
 ('m16', P+'sampling/ensemble.rs', None, '(n - burn) as f64 >= opts.min_tau_multiple * tmax', 'n as f64 >= opts.min_tau_multiple * tmax', 'e'),
 ('m17', P+'sampling/ensemble.rs', None, 'let h = splitmix64(h ^ step.wrapping_mul(0xD6E8_FEB8_6659_FD93));\n    splitmix64(h ^ walker.wrapping_mul(0xA076_1D64_78BD_642F))', 'splitmix64(h.wrapping_add(step).wrapping_add(walker))', 's'),
 ('m18', P+'sampling/nested.rs', 'seed: seed ^ 0x5eed,', 'seed ^ 0x5eed', 'seed', 'e'),
 ('m19', P+'sampling/nested.rs', None, '(information / n as f64).sqrt()', 'information / n as f64', 'e'),
 ('m20', P+'sampling/nested.rs', None, 'logaddexp(ln_l_prev, l_star) - ln_half + ln_dx', 'logaddexp(ln_l_prev, l_star) + ln_dx', 'e'),
 ('m21', P+'sampling/nested.rs', None, 'logaddexp(ln_z, l_max + ln_x) - ln_z', 'l_max + ln_x - ln_z', 'e'),
 ('m22', P+'sampling/posterior.rs', '- 0.5 * ln_det,', '0.5 * ln_det', 'ln_det', 'e'),
 ('m23', P+'sampling/posterior.rs', '0.5 * k as f64 * (2.0 * std::f64::consts::PI).ln()', '(2.0 * std::f64::consts::PI).ln()', 'std::f64::consts::PI.ln()', 'e'),
 ('m24', P+'sampling/posterior.rs', None, 'h[(a, b)] /= d[a] * d[b];', 'h[(a, b)] *= d[a] * d[b];', 's'),
 ('m25', P+'sampling/posterior.rs', None, '-0.5 * c + self.ln_norm', '-0.5 * c - self.ln_norm', 'e'),
 ('m26', P+'stats/rng.rs', 'out.push(rad * (2.0 * PI * u2).sin());', '(2.0 * PI * u2).sin()', '(2.0 * PI * u2).cos()', 'e'),
 ('m27', P+'data/noise/mod.rs', None, 'rhs -= s[i] * x[i - k - 1];', 'rhs -= s[i] * x[i - k - 1] * 0.5;', 's'),
 ('m28', P+'solve/joint.rs', 'let dof = n.saturating_sub(k).max(1);\n    let (fisher, jacobians)', 'n.saturating_sub(k).max(1)', 'n.max(1)', 'e'),
 ('m29', P+'analysis/noisy.rs', None, '(2.0 * fitj.dof as f64).sqrt()', '(fitj.dof as f64).sqrt()', 'e'),
 ('m30', P+'analysis/forecast.rs', None, '-2.0 * ln_erfc(z / std::f64::consts::SQRT_2)', '-ln_erfc(z / std::f64::consts::SQRT_2)', 'e'),
 ('m31', P+'analysis/forecast.rs', None, 'z * self.sigma_kappa_p_fixed * s', 'z * self.sigma_kappa_p_free * s', 'e'),
 ('m33', P+'report/bilby.rs', None, 'vec![("minimum", minimum), ("maximum", maximum)]', 'vec![("minimum", minimum), ("maximum", minimum)]', 'e'),
 ('m34', P+'report/bilby.rs', 'minimum: lo,\n                    maximum: hi,', 'lo', 'mean - 10.0 * sigma', 'e'),
 ('m34', P+'report/bilby.rs', 'maximum: hi,\n                }', 'hi', 'mean + 10.0 * sigma', 'e'),
 ('m35', P+'analysis/campaign.rs', None, '(l - 0.5).abs() < 0.5 * w', '(l - 0.5).abs() < w', 'e'),
 ('m37', P+'solve/joint.rs', None, 'c.inverse() * scale', 'c.inverse() * (2.0 * scale)', 'e'),
 ('m38', P+'solve/joint.rs', None, 'e * p.natural(self.full[p.index()])', 'e', 'e'),
 ('m39', P+'solve/joint.rs', 'pub fn correlation(&self) -> Option<Vec<Vec<f64>>> {\n        let c = self.cov.as_ref()?;', 'self.cov.as_ref()?', '&self.fisher', 'e'),
 ('m40', P+'solve/joint.rs', None, 'normal_equations(&jac, Some(&r), k).0', 'normal_equations(&jac[..n], Some(&r[..n]), k).0', 'e'),
]
GUARD = '''
/// Mutation schemata (not part of the library): true when `SINFONIA_MUTANT` names `id`.
#[doc(hidden)]
pub fn mutant_on(id: &str) -> bool {
    static ON: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    ON.get_or_init(|| std::env::var("SINFONIA_MUTANT").ok()).as_deref() == Some(id)
}
'''
def main():
    repo, what = sys.argv[1], sys.argv[2]
    files = {}
    for (i, f, ctx, expr, new, kind) in S:
        path = os.path.join(repo, f)
        src = files.get(path) or open(path).read()
        ctx = ctx or expr
        if ('mutant_on("%s")' % i) in src and what == 'apply':
            files[path] = src; continue
        assert src.count(ctx) == 1, (i, 'ctx count', src.count(ctx))
        assert ctx.count(expr) == 1, (i, 'expr in ctx', ctx.count(expr))
        g = 'crate::mutant_on("%s")' % i
        w = ('(if %s { %s } else { %s })' if kind == 'e' else 'if %s { %s } else { %s }') % (g, new, expr)
        if what == 'check':
            print(i, f, src[:src.index(ctx)].count('\n') + 1)
        files[path] = src.replace(ctx, ctx.replace(expr, w), 1)
    if what == 'apply':
        for p, s in files.items():
            open(p, 'w').write(s)
        lib = os.path.join(repo, 'src/lib.rs')
        s = open(lib).read()
        if 'fn mutant_on' not in s:
            open(lib, 'w').write(s + GUARD)
main()
